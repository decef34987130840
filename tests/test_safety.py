"""One writer per run, nothing loaded that can run code, bad paths refused before anything is written."""

import os
import subprocess
import sys
import time

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import td3_ant
from conftest import HOOKED, ROOT, SCRIPT, TINY, hook_env, rewards, run_cli

NAME = "TD3_AntBulletEnv-v0_0"


class MakesAFile:
    """Unpickling this creates a file: what a malicious model or checkpoint would do."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_model_file_that_would_run_code_is_refused_and_runs_nothing(tmp_path):
    evil = tmp_path / "PWNED"
    torch.save({"l1.weight": MakesAFile(str(evil))}, tmp_path / "evil_actor.pth")
    r = run_cli("--load_model", tmp_path / "evil", "--out", tmp_path / "run")
    assert r.returncode == 2 and "not a weights-only file" in r.stderr and r.stderr.count("\n") == 1
    watch = [sys.executable, os.path.join(ROOT, "watch.py"), "--load_model", str(tmp_path / "evil")]
    w = subprocess.run(watch, capture_output=True, text=True, cwd=ROOT)
    assert w.returncode == 2 and "not a weights-only file" in w.stderr and w.stderr.count("\n") == 1
    assert not evil.exists() and not (tmp_path / "run").exists()


def test_a_checkpoint_that_would_run_code_is_refused_and_runs_nothing(tmp_path):
    out, evil = tmp_path / "run", tmp_path / "PWNED"
    state = out / "checkpoints" / NAME / "state.pt"
    state.parent.mkdir(parents=True)
    torch.save({"format": td3_ant.CHECKPOINT_FORMAT, "config": MakesAFile(str(evil))}, state)
    r = run_cli("--out", out, "--resume")
    assert r.returncode == 2 and "not a weights-only file" in r.stderr and r.stderr.count("\n") == 1
    assert not evil.exists()


def test_two_runs_started_together_one_runs_the_other_is_refused_naming_the_owner(tmp_path):
    out = str(tmp_path / "run")
    procs = [subprocess.Popen([sys.executable, SCRIPT, *TINY, "--out", out], cwd=ROOT, env=hook_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]  # fmt: skip
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    err = next(e for code, e in results if code == 2)
    owner = next(p.pid for p, (code, _) in zip(procs, results, strict=True) if code == 0)
    assert f"in use by process {owner}" in err or "a run already exists" in err, (
        err
    )  # refused by lock or by the run
    assert [s for s, _ in rewards(out)] == [0, 500, 1000, 1500, 2000]


def test_resume_beside_a_live_run_is_refused_and_a_sigkilled_owner_leaves_no_lock(tmp_path):
    out = str(tmp_path / "run")
    owner = subprocess.Popen([sys.executable, HOOKED, *TINY, "--out", out], cwd=ROOT,
                             env=hook_env("STOP@step:1200"), stdout=subprocess.DEVNULL)  # fmt: skip
    while open(f"/proc/{owner.pid}/stat").read().rsplit(") ", 1)[1][0] != "T":  # it stops itself at step 1200
        assert owner.poll() is None, "the run ended before its step 1200"
        time.sleep(0.05)
    assert td3_ant.read_checkpoint(os.path.join(out, "checkpoints", NAME, "state.pt"))["t"] > 0
    r = run_cli(*TINY, "--out", out, "--resume")  # beside the live owner, which holds the run
    assert r.returncode == 2 and f"in use by process {owner.pid}" in r.stderr, r.stderr
    owner.kill()
    owner.wait()
    r = run_cli(*TINY, "--out", out, "--resume")  # the lock died with it
    assert r.returncode == 0, r.stderr
    assert [s for s, _ in rewards(out)] == [0, 500, 1000, 1500, 2000]


@pytest.mark.parametrize("case", ["out is a file", "out cannot be created", "load_model is a folder"])
def test_bad_paths_fail_before_anything_is_written(tmp_path, case):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    argv, message = {
        "out is a file": (["--out", a_file], "is a file, not a folder"),
        "out cannot be created": (["--out", a_file / "run"], "cannot be created"),
        "load_model is a folder": (["--out", tmp_path / "run", "--load_model", tmp_path], "is a folder"),
    }[case]  # fmt: skip
    r = run_cli(*TINY, *argv)
    assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["a_file"] and a_file.read_text() == "x"


FLAGS = [f"--{f.name}" for f in td3_ant.dataclasses.fields(td3_ant.Config) if f.name != "out"]
ODD = st.sampled_from(["-1", "0", "1", "2", "1e30", "-1e30", "nan", "inf", "-inf", "abc", "", "0.5", "3", "TD3",
                       "DDPG", "cpu", "cuda", "bf16", "default", "1e4", "5e-1"])  # fmt: skip
ARGS = st.lists(st.one_of(st.sampled_from(FLAGS), ODD, st.sampled_from(["--no-twin", "--bogus", "--resume"])),
                max_size=6)  # fmt: skip


@settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(ARGS)
def test_any_command_line_exits_0_or_2_with_one_line_and_nothing_under_out(tmp_path_factory, args):
    out = tmp_path_factory.mktemp("cli") / "run"
    argv = ["--out", str(out), *args, "--max_timesteps", "0"]  # a run never starts: validation decides
    code, err = call_main(argv)
    assert (
        code == 2
        and err.count("\n") == 1
        and err.startswith("td3_ant.py: error: ")
        and "Traceback" not in err
    )
    assert not out.exists()


def call_main(argv):
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            code = td3_ant.main(argv)
        except SystemExit as e:  # argparse's errors
            code = e.code
    return code, err.getvalue()
