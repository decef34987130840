"""Runs survive being killed: exact resume, atomic checkpoints, refusals, divergence guard."""
import hashlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

import td3_ant
from conftest import ROOT, TINY, csv_rows, log_lines, rewards, run_cli, start_cli, wait_for_step

NAME = "TD3_AntBulletEnv-v0_0"


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """One uninterrupted tiny run; the tests compare against it and copy it."""
    out = str(tmp_path_factory.mktemp("baseline") / "run")
    r = run_cli(*TINY, "--out", out)
    assert r.returncode == 0, r.stderr
    return out


def copy_of(baseline, tmp_path):
    out = str(tmp_path / "run")
    shutil.copytree(baseline, out)
    return out


def digest(folder):
    h = hashlib.sha256()
    for root, _, files in sorted(os.walk(folder)):
        for name in sorted(files):
            with open(os.path.join(root, name), "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()


def test_the_same_seed_twice_gives_the_same_csv_and_log(baseline, tmp_path):
    out = str(tmp_path / "again")
    assert run_cli(*TINY, "--out", out, "--no-async_eval").returncode == 0
    assert rewards(out) == rewards(baseline)  # and evaluating in-process equals the worker process
    assert log_lines(out) == log_lines(baseline)
    assert len(rewards(out)) == 5 and len(set(r for _, r in rewards(out))) > 1


@pytest.mark.parametrize("kill_at", [700, 1500])
def test_sigkill_then_resume_is_bit_identical_to_an_uninterrupted_run(baseline, tmp_path, kill_at):
    out = str(tmp_path / "run")
    proc = start_cli(*TINY, "--out", out)
    wait_for_step(out, kill_at, proc)
    proc.kill()
    proc.wait()
    assert rewards(out) != rewards(baseline)  # it was really cut short
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert rewards(out) == rewards(baseline)
    assert log_lines(out) == log_lines(baseline)  # no line lost, none twice
    assert "# resumed at step" in r.stdout


def checkpoint_is_readable(out):
    path = os.path.join(out, "checkpoints", NAME, "state.pt")
    if not os.path.exists(path):
        return False
    st = td3_ant.read_checkpoint(path)
    for start, stop in st["chunks"]:
        import numpy as np
        assert np.load(os.path.join(out, "checkpoints", NAME, "buffer", f"{start:012d}-{stop:012d}.npy")).shape[0] == stop - start
    return True


def test_repeated_kills_never_leave_an_unreadable_checkpoint(baseline, tmp_path):
    """Kill at many instants (checkpoints are frequent here), resume each time; the end is still exact."""
    out = str(tmp_path / "run")
    args = [*TINY, "--out", out, "--no-async_eval"]
    import random
    rnd = random.Random(0)
    first = True
    for _ in range(4):
        proc = start_cli(*args, *([] if first else ["--resume"]))
        try:
            proc.wait(timeout=rnd.uniform(2.5, 5.0))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.returncode == 0:
            break
        if checkpoint_is_readable(out):
            first = False
    r = run_cli(*args, *([] if first else ["--resume"]))
    assert r.returncode == 0, r.stderr
    assert rewards(out) == rewards(baseline)


def test_sigterm_checkpoints_and_resume_finishes(tmp_path):
    out = str(tmp_path / "run")
    proc = start_cli(*TINY, "--out", out)
    wait_for_step(out, 900, proc)
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143
    assert "stopped by SIGTERM" in stdout and "--resume" in stdout
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    steps = [s for s, _ in rewards(out)]
    assert steps == [0, 500, 1000, 1500, 2000]  # no evaluation lost or written twice
    lines = log_lines(out)
    assert lines.count("-" * 39) == 10


def test_resume_needs_only_the_run_name_and_out(baseline, tmp_path):
    out = copy_of(baseline, tmp_path)  # made with --hidden 32 32 --batch_size 32: not repeated here
    r = run_cli("--out", out, "--resume", "--max_timesteps", "2500")
    assert r.returncode == 0, r.stderr
    assert [s for s, _ in rewards(out)] == [0, 500, 1000, 1500, 2000, 2500]


def test_a_finished_run_can_be_extended(baseline, tmp_path):
    out = copy_of(baseline, tmp_path)
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 0 and "already has 2000 steps" in r.stdout
    r = run_cli(*TINY[2:], "--max_timesteps", "2500", "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "extending the run from 2000 to 2500 steps" in r.stdout
    assert rewards(out)[:5] == rewards(baseline) and [s for s, _ in rewards(out)][5:] == [2500]


def test_an_existing_run_is_never_overwritten(baseline, tmp_path):
    out = copy_of(baseline, tmp_path)
    before = digest(out)
    r = run_cli(*TINY, "--out", out)
    assert r.returncode == 2 and "--resume" in r.stderr and "another --out" in r.stderr
    assert digest(out) == before


@pytest.mark.parametrize("change, message", [
    (["--buffer_size", "5000"], "--buffer_size is 5000 but the run under --out was made with 1000000"),
    (["--hidden", "64", "64"], "--hidden is (64, 64) but the run under --out was made with (32, 32)"),
    (["--seed", "1"], "--out holds the run TD3_AntBulletEnv-v0_0 (--seed 0, not 1)"),
    (["--tau", "0.01"], "--tau 0.01 differs from the run's 0.005"),
    (["--max_timesteps", "1000"], "--max_timesteps 1000 is below the run's 2000"),
])
def test_resume_refuses_structural_differences(baseline, tmp_path, change, message):
    out = copy_of(baseline, tmp_path)
    before = digest(out)
    r = run_cli(*TINY, *change, "--out", out, "--resume")
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert digest(out) == before


@pytest.mark.parametrize("damage", ["truncated", "corrupted", "foreign", "missing chunk"])
def test_a_bad_checkpoint_is_refused_and_nothing_overwritten(baseline, tmp_path, damage):
    out = copy_of(baseline, tmp_path)
    state = os.path.join(out, "checkpoints", NAME, "state.pt")
    data = open(state, "rb").read()
    if damage == "truncated":
        open(state, "wb").write(data[: len(data) // 2])
    elif damage == "corrupted":
        open(state, "wb").write(data[:100] + bytes(b ^ 0x5A for b in data[100:5000]) + data[5000:])
    elif damage == "foreign":
        torch.save({"model": torch.zeros(3)}, state)
    else:
        chunks = os.path.join(out, "checkpoints", NAME, "buffer")
        os.unlink(os.path.join(chunks, sorted(os.listdir(chunks))[0]))
    before = digest(out)
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().startswith("td3_ant.py: error: --resume:") and "Traceback" not in r.stderr
    assert ("not a td3_ant.py checkpoint" if damage == "foreign" else
            "damaged or incomplete" if damage == "missing chunk" else "cannot read") in r.stderr
    assert digest(out) == before


def test_divergence_stops_with_exit_3_and_keeps_the_last_good_checkpoint(tmp_path):
    out = str(tmp_path / "run")
    r = run_cli(*TINY, "--lr", "1e30", "--out", out, "--no-async_eval")
    assert r.returncode == 3
    assert re.fullmatch(r"td3_ant.py: diverged: non-finite critic loss at step 5\d\d; the last good checkpoint is kept in .*\n",
                        r.stderr), r.stderr
    st = td3_ant.read_checkpoint(os.path.join(out, "checkpoints", NAME, "state.pt"))
    assert st["t"] <= 500 and bool(torch.isfinite(st["agent"]["critic"]).all())


def test_a_disk_error_while_saving_keeps_the_previous_checkpoint(baseline, tmp_path, monkeypatch, capsys):
    out = copy_of(baseline, tmp_path)
    state = os.path.join(out, "checkpoints", NAME, "state.pt")
    before = open(state, "rb").read()

    def refuse(path, write):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(td3_ant, "atomic_write", refuse)
    code = td3_ant.main([*TINY[2:], "--max_timesteps", "2500", "--out", out, "--resume", "--no-async_eval"])
    err = capsys.readouterr().err
    assert code == 1 and "No space left on device" in err and "the last checkpoint there is kept" in err
    assert open(state, "rb").read() == before


def test_atomic_write_killed_midway_leaves_the_old_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")
    code = ("import sys, time; sys.path.insert(0, %r); import td3_ant\n"
            "def slow(f):\n    for _ in range(100):\n        f.write(b'x' * 1000); f.flush(); time.sleep(0.01)\n"
            "td3_ant.atomic_write(%r, slow)\n") % (ROOT, str(path))
    for delay in (0.3, 0.6, 0.9):
        proc = subprocess.Popen([sys.executable, "-c", code])
        try:
            proc.wait(timeout=delay + 2.0)  # imports take a while; the write itself takes ~1 s
        except subprocess.TimeoutExpired:
            pass
        proc.kill()
        proc.wait()
        assert path.read_bytes() in (b"old", b"x" * 100_000)


def eval_worker_pid(parent):
    """The spawned evaluation worker among the run's child processes (not multiprocessing's tracker)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = open(f"/proc/{pid}/stat").read()
            cmdline = open(f"/proc/{pid}/cmdline").read()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == parent and "spawn_main" in cmdline:
            return int(pid)
    raise AssertionError("no evaluation worker found")


def test_a_dead_evaluation_worker_stops_the_run_cleanly_and_resume_finishes_it(baseline, tmp_path):
    out = str(tmp_path / "run")
    proc = start_cli(*TINY, "--out", out)
    wait_for_step(out, 700, proc)
    os.kill(eval_worker_pid(proc.pid), signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert re.fullmatch(r"td3_ant.py: error: the evaluation worker process died \(killed by signal 9 \(SIGKILL\)\); "
                        r"the last checkpoint is kept in .*: continue with --resume \(the evaluation runs again\)\n", err)
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert rewards(out) == rewards(baseline) and log_lines(out) == log_lines(baseline)


@pytest.mark.parametrize("evaluator", ["worker", "inline"])
def test_a_failing_evaluation_is_one_error_with_its_traceback(evaluator):
    flat, shapes = torch.zeros(3), {"w": (3,)}
    ev = td3_ant.EvalWorker() if evaluator == "worker" else td3_ant.InlineEvaluator()
    try:
        with pytest.raises(td3_ant.EvalError) as e:
            ev.submit(5000, flat, shapes, "NoSuchEnv-v0", 0, 1)
            ev.results(block=True)
    finally:
        ev.close()
    assert e.value.args[0] == "the evaluation of step 5000 failed: UsageError: unknown --env 'NoSuchEnv-v0'"
    assert "Traceback" in e.value.args[1] and "make_env" in e.value.args[1]


def test_a_run_killed_before_its_first_checkpoint_starts_again(baseline, tmp_path):
    """The first seconds leave only a log header; a plain rerun starts over, --resume says so."""
    out = str(tmp_path / "run")
    os.makedirs(os.path.join(out, "results"))
    header = [x for x in open(os.path.join(baseline, "results", NAME + ".log")) if x.startswith("#")][:2]
    open(os.path.join(out, "results", NAME + ".log"), "w").writelines(header)
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 2 and "stopped before its first checkpoint" in r.stderr and "without --resume" in r.stderr
    r = run_cli(*TINY, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "# started again: the run here had stopped before its first checkpoint" in r.stdout
    assert rewards(out) == rewards(baseline) and log_lines(out) == log_lines(baseline)


def test_results_without_a_checkpoint_are_never_overwritten(baseline, tmp_path):
    """A clone of committed results has CSV and log but no checkpoint: still a run, kept."""
    out = copy_of(baseline, tmp_path)
    shutil.rmtree(os.path.join(out, "checkpoints"))
    before = digest(out)
    r = run_cli(*TINY, "--out", out)
    assert r.returncode == 2 and "a run already exists" in r.stderr
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 2 and "no checkpoint" in r.stderr and "stopped before" not in r.stderr
    assert digest(out) == before


def test_the_evaluation_worker_does_not_outlive_a_killed_run(tmp_path):
    out = str(tmp_path / "run")
    proc = start_cli(*TINY, "--out", out)
    wait_for_step(out, 600, proc)
    worker = eval_worker_pid(proc.pid)
    proc.kill()
    proc.wait()
    for _ in range(100):  # it notices within about a second, once its current evaluation is done
        if not os.path.exists(f"/proc/{worker}") or open(f"/proc/{worker}/stat").read().split(") ")[1][0] == "Z":
            break
        time.sleep(0.1)
    else:
        os.kill(worker, signal.SIGKILL)
        raise AssertionError("the evaluation worker outlived its run")
