"""sweep.py: the grid as Ray tasks, idempotent, resumable after a lost process, bad input refused."""

import os
import subprocess
import sys
import time

import pytest

from conftest import ROOT, TINY, hook_env, rewards, run_cli

SWEEP = os.path.join(ROOT, "sweep.py")
SHORT = [*TINY, "--max_timesteps", "1200", "--eval_freq", "400"]  # 1200 steps, evaluations at 0, 400, ...
GRID = ["--variants", "td3", "nodelay", "--seeds", "0-1", "--num_cpus", "2", "--", *SHORT]


def sweep(*args, env=None, timeout=600):
    return subprocess.run([sys.executable, SWEEP, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env=env or hook_env())  # fmt: skip


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """The 2 x 2 grid, one run of it SIGKILLed once at step 900 (the task is retried and resumes)."""
    out = str(tmp_path_factory.mktemp("grid") / "runs")
    env = hook_env("KILL@step:900")
    env["TD3_ANT_TEST_SIGNAL_ONCE"] = str(tmp_path_factory.mktemp("once") / "fired")  # one process, once
    r = sweep("--out", out, *GRID, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert os.path.exists(env["TD3_ANT_TEST_SIGNAL_ONCE"])  # the kill did land in one of the runs
    return out, r.stdout


def test_the_grid_equals_the_same_runs_made_directly(grid, tmp_path):
    out, stdout = grid
    for variant, flags in (("td3", []), ("nodelay", ["--policy_freq", "1"])):
        for seed in (0, 1):
            direct = str(tmp_path / f"{variant}{seed}")
            assert run_cli(*SHORT, *flags, "--seed", seed, "--out", direct, "--no-async_eval").returncode == 0
            name = f"TD3_AntBulletEnv-v0_{seed}"
            assert rewards(os.path.join(out, f"{variant}_seed{seed}"), name) == rewards(direct, name)
    assert "grid done in" in stdout and "tables:" in stdout


def test_a_second_call_on_a_finished_grid_does_nothing_and_says_so(grid):
    out, _ = grid
    start = time.monotonic()
    r = sweep("--out", out, *GRID)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("finished (1200 steps), skipped") == 4 and "starts" not in r.stdout
    assert time.monotonic() - start < 60  # no Ray is started for a finished grid


@pytest.mark.parametrize("args, message", [
    (["--variants", "td4"], "unknown variant 'td4'"),
    (["--seeds", "3-1"], "empty or negative range"),
    (["--seeds", "x"], "not a seed or a range"),
    (["--", "--tau", "5"], "td3_ant.py refuses --tau 5"),
    (["--address", "127.0.0.1:1"], "cannot reach a Ray head there"),
])  # fmt: skip
def test_bad_grid_input_exits_2_with_one_line_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "runs"
    r = sweep("--out", out, *args, timeout=120)
    assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()
