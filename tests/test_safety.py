"""One writer per run, nothing loaded that can run code, bad paths refused before anything is written."""

import functools
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import td3_ant
from conftest import HOOKED, PENDULUM, PENDULUM_NAME, ROOT, TINY, hook_env, rewards, run_cli, run_main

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
    watch = [sys.executable, os.path.join(ROOT, "tools", "watch.py"), "--load_model", str(tmp_path / "evil")]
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


def stopped(proc):
    """Whether the process is stopped (SIGSTOP): the state letter of /proc/<pid>/stat."""
    return open(f"/proc/{proc.pid}/stat").read().rsplit(") ", 1)[1][0] == "T"


SHORTER = [*PENDULUM, "--max_timesteps", "1000"]  # a run to hold its lock: no more steps needed


def test_a_second_run_while_the_first_holds_the_lock_is_refused_naming_the_first_ones_pid(tmp_path):
    out = str(tmp_path / "run")
    # the first run stops itself inside its first atomic write (its step-0 state): it holds the lock, and no
    # checkpoint or CSV exists yet, so nothing but the lock can refuse the second run
    first = subprocess.Popen([sys.executable, HOOKED, *SHORTER, "--out", out], cwd=ROOT, env=hook_env("STOP@write:1"),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        while not stopped(first):
            assert first.poll() is None, "the first run ended before its first write"
            time.sleep(0.05)
        paths = td3_ant.RunPaths(td3_ant.Config(out=out, env="Pendulum-v1"))
        assert not os.path.exists(paths.checkpoint) and not os.path.exists(paths.csv)
        r = run_cli(*SHORTER, "--out", out)
        assert r.returncode == 2, r.stderr
        assert (
            r.stderr
            == f"td3_ant.py: error: the run {PENDULUM_NAME} under --out is in use by process {first.pid}\n"
        )
    finally:
        first.send_signal(signal.SIGCONT)
        _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err  # the refused run left the first one's run alone
    assert [s for s, _ in rewards(out, PENDULUM_NAME)] == [0, 500, 1000]


@pytest.mark.slow
def test_resume_beside_a_live_run_is_refused_and_a_sigkilled_owner_leaves_no_lock(tmp_path):
    out = str(tmp_path / "run")
    owner = subprocess.Popen([sys.executable, HOOKED, *PENDULUM, "--out", out], cwd=ROOT,
                             env=hook_env("STOP@step:1200"), stdout=subprocess.DEVNULL)  # fmt: skip
    while open(f"/proc/{owner.pid}/stat").read().rsplit(") ", 1)[1][0] != "T":  # it stops itself at step 1200
        assert owner.poll() is None, "the run ended before its step 1200"
        time.sleep(0.05)
    assert (
        td3_ant.read_checkpoint(os.path.join(out, "checkpoints", PENDULUM_NAME, "state.pt"))["run"]["t"] > 0
    )
    r = run_cli(*PENDULUM, "--out", out, "--resume")  # beside the live owner, which holds the run
    assert r.returncode == 2 and f"in use by process {owner.pid}" in r.stderr, r.stderr
    owner.kill()
    owner.wait()
    r = run_cli(*PENDULUM, "--out", out, "--resume")  # the lock died with it
    assert r.returncode == 0, r.stderr
    assert [s for s, _ in rewards(out, PENDULUM_NAME)] == [0, 500, 1000, 1500, 2000]


@pytest.mark.parametrize("case", ["out is a file", "out cannot be created", "load_model is a folder"])
def test_bad_paths_fail_before_anything_is_written(tmp_path, capsys, case):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    argv, message = {
        "out is a file": (["--out", a_file], "is a file, not a folder"),
        "out cannot be created": (["--out", a_file / "run"], "cannot be created"),
        "load_model is a folder": (["--out", tmp_path / "run", "--load_model", tmp_path], "is a folder"),
    }[case]  # fmt: skip
    run = (
        run_cli if case == "out cannot be created" else functools.partial(run_main, capsys)
    )  # the last: later
    r = run(*TINY, *argv)
    assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["a_file"] and a_file.read_text() == "x"


def test_a_file_where_the_run_writes_a_folder_is_refused_before_its_run_starts(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "models").write_text("x")  # where --save_model writes its files
    r = run_main(capsys, *PENDULUM, "--out", out)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"--out {out} cannot be written (FileExistsError: " in r.stderr
    assert not (out / "results").exists() or not os.listdir(out / "results")  # no log, no record
    assert not os.path.exists(td3_ant.RunPaths(td3_ant.Config(env="Pendulum-v1", out=str(out))).checkpoint)


FLAGS = [f"--{f.name}" for f in td3_ant.dataclasses.fields(td3_ant.Config) if f.name != "out"]
FLAGS += [f"--no-{f.name}" for f in td3_ant.dataclasses.fields(td3_ant.Config) if f.type == "bool"]
VALUES = [
    "-1",
    "0",
    "1",
    "2",
    "3",
    "0.5",
    "2.5",
    "1e3",
    "5e-1",
    "1e30",
    "-1e30",
    "1e308",
    "5e-324",
    "3e9",
    "2147483648",
    "nan",
    "inf",
    "-inf",
    "abc",
    "",
    "\u0663",
    "\uff11",
    "\u00fc",
    "TD3",
    "DDPG",
    "bf16",
    "fp32",
    "default",
    "Pendulum-v1",
]  # fmt: skip (huge, tiny, negative, float-for-int, NaN, unicode)
ODD = st.lists(st.sampled_from(VALUES), min_size=0, max_size=2)
FIELDS = {f"--{f.name}": f for f in td3_ant.dataclasses.fields(td3_ant.Config)}
SMALL = {"--hidden": ["32", "32"], "--buffer_size": ["1e3"], "--batch_size": ["32"], "--env": ["Pendulum-v1"],
         "--policy_noise": ["0.2"], "--policy_freq": ["2"], "--threads": ["1"], "--load_model": [""]}  # fmt: skip


def good_values(flag):
    """A value the flag takes (small, so that a Run is quick to build): most lines should pass every check."""
    field = FIELDS.get(flag)
    if field is None or field.type == "bool":
        return []
    return SMALL.get(flag, [str(field.default)])


PAIR = st.sampled_from(FLAGS).flatmap(  # a flag with a good value four times in five, else 0-2 odd ones
    lambda flag: st.tuples(st.just(flag), st.sampled_from(range(5)).flatmap(
        lambda k: ODD if k == 0 else st.just(good_values(flag)))))  # fmt: skip
ARGS = st.lists(st.one_of(PAIR, st.tuples(st.sampled_from(["--bogus", "--resume"]), st.just([]))), max_size=6)


def call_main_until_training(out, argv):
    """td3_ant.main as the command line runs it, up to and with the construction of the Run; its training
    replaced by a stub, and so is its start with other numerics (a command starts again, this process
    cannot). (exit code, stderr, whether training was reached)."""
    import contextlib
    import io
    from unittest import mock

    reached, err, threads = [], io.StringIO(), torch.get_num_threads()
    with (
        contextlib.redirect_stderr(err),
        mock.patch.object(td3_ant, "run_training", lambda run: reached.append(run) or 0),
        mock.patch.object(td3_ant, "restart_with_numerics", lambda *args: None),
    ):
        try:
            code = td3_ant.main(["--out", str(out), *argv])
        except SystemExit as e:  # argparse's errors
            code = e.code
        finally:
            torch.set_num_threads(threads)
    return code, err.getvalue(), bool(reached)


@settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(ARGS)
def test_any_command_line_exits_0_or_2_with_one_line_and_nothing_under_out(tmp_path_factory, args):
    """Every check is reached (nothing stops them early), and the Run is built when they pass."""
    out = tmp_path_factory.mktemp("cli") / "run"
    argv = [token for flag, values in args for token in (flag, *values)]
    code, err, trained = call_main_until_training(out, argv)
    event(f"exit {code}")  # --hypothesis-show-statistics: how many lines passed every check
    if code == 2:
        assert err.count("\n") == 1 and err.startswith("td3_ant.py: error: ") and "Traceback" not in err, err
        assert not out.exists()
    else:
        assert code == 0 and err == "" and trained, (code, err)


@pytest.mark.parametrize("argv", [
    ["--buffer_size", "1e3", "--hidden", "1e3", "3", "--seed", "\u0663"],  # ARABIC-INDIC DIGIT THREE is 3
    ["--env", "Pendulum-v1", "--threads", "2", "--precision", "bf16", "--no-twin", "--batch_size", "1"],
    ["--seed", "2147483647", "--eval_episodes", "1e30", "--max_timesteps", "1e30", "--tensorboard"],
])  # fmt: skip
def test_command_lines_at_the_edges_of_every_range_reach_training(tmp_path, argv):
    code, err, trained = call_main_until_training(tmp_path / "run", argv)
    assert code == 0 and err == "" and trained, err


def fake_machine(root, cgroup_line, files):
    """A /proc and a /sys/fs/cgroup under `root`: MemAvailable 8 GB, the process in `cgroup_line`'s cgroup."""
    for path, text in {"proc/meminfo": "MemTotal: 9999999 kB\nMemAvailable: 8000000 kB\n",
                       "proc/self/cgroup": cgroup_line + "\n", **files}.items():  # fmt: skip
        os.makedirs(os.path.dirname(root / path), exist_ok=True)
        (root / path).write_text(text)
    return td3_ant.memory_free(str(root / "proc"), str(root / "cgroup"))


def test_free_memory_is_the_least_of_the_machine_and_its_memory_cgroups(tmp_path):
    """A container's or a cluster job's limit (cgroup v2's memory.max), up the process's cgroup."""
    v2 = {"cgroup/job/memory.max": "2000000000\n", "cgroup/job/memory.current": "1500000000\n"}
    assert fake_machine(tmp_path / "v2", "0::/job", v2) == 2_000_000_000
    leaf = {"cgroup/job/step_0/memory.max": "max\n"}
    assert fake_machine(tmp_path / "parent", "0::/job/step_0", {**v2, **leaf}) == 2_000_000_000  # the job's
    tighter = {"cgroup/job/step_0/memory.max": "1000000000\n"}
    assert fake_machine(tmp_path / "leaf", "0::/job/step_0", {**v2, **tighter}) == 1_000_000_000
    unlimited = {"cgroup/job/memory.max": "max\n"}
    assert fake_machine(tmp_path / "none", "0::/job", unlimited) == 8_192_000_000  # MemAvailable
    v1 = {"cgroup/memory/memory.limit_in_bytes": "3000000000\n"}
    assert fake_machine(tmp_path / "v1", "4:memory:/docker/abc", v1) == 8_192_000_000  # v1: MemAvailable only
    assert td3_ant.memory_free(str(tmp_path / "nothing"), str(tmp_path / "nothing")) is None


@pytest.mark.parametrize("argv, message", [
    (["--threads", "100000"], "--threads must be 1 to"),
    (["--threads", "1e30"], "--threads must be 1 to"),
    (["--seed", "1e30"], "--seed must be 0 to 2**31 - 1"),
    (["--seed", "2147483648"], "--seed must be 0 to 2**31 - 1"),
    (["--buffer_size", "1e30"], "of replay memory; this run can have"),
    (["--buffer_size", "3e9"], "--buffer_size 3000000000 needs 792 GB of replay memory; this run can have"),
    (["--hidden", "100000", "100000"], "--hidden 100000 100000 needs 600 GB for the networks; this run can have"),
])  # fmt: skip
def test_a_flag_that_sizes_a_resource_is_refused_before_anything_is_allocated(tmp_path, argv, message):
    """As a user runs it: a subprocess, so that a crash (a segfault, an allocation) would show."""
    out = tmp_path / "run"
    r = run_cli(*argv, "--max_timesteps", "100", "--start_timesteps", "50", "--eval_freq", "50", "--out", out)
    assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()
