"""sweep.py: the grid as Ray tasks, idempotent, resumable after a lost process, bad input refused."""

import os
import signal
import subprocess
import sys

import pytest

from conftest import HOOKED, ROOT, TINY, hook_env, process_state, run_cli, same_run, wait_for

pytestmark = [pytest.mark.xdist_group("ray"), pytest.mark.slow]  # one local Ray at a time, started first
SWEEP = os.path.join(ROOT, "tools", "sweep.py")
SHORT = [*TINY, "--max_timesteps", "1200", "--eval_freq", "400"]  # 1200 steps, evaluations at 0, 400, ...
ENVS = ["HopperBulletEnv-v0", "Pendulum-v1"]  # a Bullet env and a gymnasium one
GRID = ["--envs", *ENVS, "--variants", "nodelay", "--seeds", "0", "--num_cpus", "2", "--", *SHORT]  # 2 runs


def sweep(*args, env=None, timeout=600):
    return subprocess.run([sys.executable, SWEEP, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env=env or hook_env())  # fmt: skip


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """A grid of two envs, one run of it SIGKILLed once at step 900 (the task is retried and resumes)."""
    out = str(tmp_path_factory.mktemp("grid") / "runs")
    env = hook_env("KILL@step:900")
    env["TD3_ANT_TEST_SIGNAL_ONCE"] = str(tmp_path_factory.mktemp("once") / "fired")  # one process, once
    r = sweep("--out", out, "--script", HOOKED, *GRID, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert os.path.exists(env["TD3_ANT_TEST_SIGNAL_ONCE"])  # the kill did land in one of the runs
    return out, r.stdout


def test_the_grid_equals_the_same_runs_made_directly(grid, tmp_path):
    out, stdout = grid
    folders = sorted(d for d in os.listdir(out) if not d.startswith("."))
    assert folders == sorted(f"{e}_nodelay_seed0" for e in ENVS)
    retried = [line for line in stdout.splitlines() if "retried" in line]
    assert len(retried) == 1 and retried[0].endswith("died (killed by SIGKILL)"), stdout
    for env in ENVS:  # the variant's flags and the env reach each run
        direct = str(tmp_path / env)
        made = run_cli(*SHORT, "--policy_freq", "1", "--env", env, "--seed", 0, "--out", direct)
        assert made.returncode == 0, made.stderr
        name = f"TD3_{env}_0"
        assert same_run(os.path.join(out, f"{env}_nodelay_seed0"), direct, name)  # rewards, log, train CSV
    assert "grid done in" in stdout and "tables:" in stdout


def test_a_second_call_on_a_finished_grid_does_nothing_and_says_so(grid):
    out, _ = grid
    r = sweep("--out", out, *GRID)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("finished (1200 steps), skipped") == 2 and "starts" not in r.stdout
    assert "grid done in" not in r.stdout  # no Ray was started for a finished grid


@pytest.mark.parametrize("args, message", [
    (["--variants", "td4"], "unknown variant 'td4'"),
    (["--seeds", "3-1"], "empty or negative range"),
    (["--seeds", "x"], "not a seed or a range"),
    (["--", "--tau", "5"], "td3_ant.py refuses --tau 5"),
    (["--address", "127.0.0.1:1"], "cannot reach a Ray head there"),
    (["--envs", "Pendulum-v1", "Hoppr-v0"], "--envs: unknown --env 'Hoppr-v0'"),
    (["--envs", "CartPole-v1"], "needs a continuous (Box) action space"),
    (["--envs", "Pendulum-v1", "--", "--env", "Pendulum-v1"], "--env after -- is set by the sweep for each run"),
    (["--", "--out", "elsewhere"], "--out after -- is set by the sweep for each run"),
    (["--", "--load_model", "."], "--load_model . is a folder, not a file prefix"),
    (["--envs", "Hopper-v5"], "--envs: --env Hopper-v5: DependencyNotInstalled"),
])  # fmt: skip
def test_bad_grid_input_exits_2_with_one_line_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "runs"
    r = sweep("--out", out, *args, timeout=120)
    assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()


def pending_sigterm(pid):
    """Whether a SIGTERM waits for the (stopped) process `pid`."""
    with open(f"/proc/{pid}/status") as f:
        fields = dict(line.split(":", 1) for line in f)
    return any(int(fields[k], 16) & (1 << (signal.SIGTERM - 1)) for k in ("SigPnd", "ShdPnd"))


def test_sigterm_stops_every_run_with_a_checkpoint_and_prints_the_command_to_continue(tmp_path):
    out = tmp_path / "runs"
    args = [
        "--out",
        out,
        "--script",
        HOOKED,
        "--variants",
        "td3",
        "--seeds",
        "0",
        "--num_cpus",
        "1",
        "--",
        *SHORT,
    ]
    proc = subprocess.Popen([sys.executable, SWEEP, *map(str, args)], cwd=ROOT, env=hook_env("STOP@step:600"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    lock = out / "td3_seed0" / ".td3_ant-TD3_AntBulletEnv-v0_0.lock"

    def stopped_pid():  # the run stops itself (SIGSTOP) at step 600
        assert proc.poll() is None, proc.communicate()
        text = lock.read_text().strip() if lock.exists() else ""
        return int(text) if text and process_state(text) == "T" else None

    wait_for(stopped_pid, "the run stopped itself at step 600", timeout=240)
    pid = stopped_pid()
    proc.send_signal(signal.SIGTERM)  # the sweep asks its runs to stop ...
    wait_for(lambda: pending_sigterm(pid), "the sweep told the run to stop")
    os.kill(pid, signal.SIGCONT)  # ... and the run, going on, takes that SIGTERM at step 600 and ends there:
    # its resume goes on from its last checkpoint
    stdout, _ = proc.communicate(timeout=300)
    assert proc.returncode == 143, stdout
    assert f"Continue with: python tools/sweep.py {' '.join(map(str, args))}" in stdout
    log = (out / "td3_seed0" / "results" / "TD3_AntBulletEnv-v0_0.log").read_text()
    assert "# stopped by SIGTERM at step 600; --resume goes on from the checkpoint at step " in log


def test_a_stop_cancels_only_the_tasks_that_run_no_td3_ant_py(tmp_path):
    """sweep.waits_in_queue on the attempts file: a task that never started, or whose last attempt ended (its
    td3_ant.py died, or its node is gone), runs nothing and may be cancelled; an exit belongs to the attempt
    it names, not to a retry that started meanwhile."""
    import sweep

    out, no_nodes = str(tmp_path), lambda: set()
    assert sweep.waits_in_queue(sweep.read_attempts(out, "s"), no_nodes)  # no attempt yet
    sweep.note_attempt(out, "s", attempt="a1", node="n1", ip="10.0.0.1")
    sweep.note_attempt(out, "other", attempt="b1", node="n1", ip="10.0.0.1")  # another sweep's: ignored
    attempts = sweep.read_attempts(out, "s")
    assert [a["attempt"] for a in attempts] == ["a1"]
    assert not sweep.waits_in_queue(attempts, lambda: {"n1"})  # running on a live node
    assert sweep.waits_in_queue(attempts, lambda: {"n2"})  # its node is gone: a retry
    sweep.note_attempt(out, "s", attempt="a2", node="n2", ip="10.0.0.2")  # a retry, started before ...
    sweep.note_attempt(out, "s", attempt="a1", exit=-9)  # ... the first attempt's exit was written
    attempts = sweep.read_attempts(out, "s")
    assert [a.get("exit") for a in attempts] == [-9, None]
    assert not sweep.waits_in_queue(attempts, lambda: {"n1", "n2"})  # the retry runs
    sweep.note_attempt(out, "s", attempt="a2", exit=1)

    def never():
        raise AssertionError("the live nodes were asked for, though the last attempt had ended")

    assert sweep.waits_in_queue(sweep.read_attempts(out, "s"), never)
