"""A stop ends at once: SIGINT or SIGTERM end a run at its next step, mid-episode or mid-evaluation; the record
says stopped, and --resume goes on from the last checkpoint, bit for bit as the uninterrupted run. Stops land
by step (the hook), never by time."""

import os
import subprocess
import sys

import pytest

from conftest import (
    PENDULUM,
    PENDULUM_NAME,
    ROOT,
    TINY,
    hook_env,
    record,
    rewards,
    run_cli,
    same_run,
)


def checkpoint_step(out, name="TD3_AntBulletEnv-v0_0"):
    import torch

    return torch.load(os.path.join(out, "checkpoints", name, "state.pt"), weights_only=True)["run"]["t"]


@pytest.mark.parametrize(
    "sig, code, at, check",
    [("INT", 130, 1000, 3), pytest.param("TERM", 143, 650, 1, marks=pytest.mark.slow)],
)
def test_a_stop_ends_the_run_at_that_step_and_the_printed_command_continues_bit_for_bit(
    pendulum_baseline, tmp_path, sig, code, at, check
):
    """INT inside the evaluation of step 1000 (its third step); TERM mid-episode at step 650. The run ends
    there, its record says stopped, and the command it prints goes on from its last checkpoint."""
    out = str(tmp_path / "run")
    r = run_cli(*PENDULUM, "--out", out, signal_at=f"{sig}@step:{at}#{check}")
    assert r.returncode == code, r.stderr
    saved = checkpoint_step(out, PENDULUM_NAME)
    stopped = f"stopped by SIG{sig} at step {at}; --resume goes on from the checkpoint at step {saved}"
    assert f"# {stopped}. Continue with: python td3_ant.py" in r.stdout and 0 < saved < at
    assert f"Total Timesteps: {at + 1} " not in r.stdout  # not one step more
    if sig == "INT":  # inside that evaluation: its result not printed
        assert "Average Reward" not in r.stdout.split(f"Total Timesteps: {at} ")[1]
    made = record(out, PENDULUM_NAME)
    assert (made["status"], made["reason"], made["steps"], made["checkpoint"]) == (
        "stopped",
        stopped,
        at,
        saved,
    )
    command = r.stdout.split("Continue with: ")[1].split()
    assert made["resume_command"] == " ".join(command) and command[-1] == "--resume"
    r = subprocess.run(
        [sys.executable, *command[1:]], capture_output=True, text=True, cwd=ROOT, env=hook_env()
    )
    assert r.returncode == 0, r.stderr
    assert f"# resumed at step {saved} from" in r.stdout and "not bit-identical" not in r.stdout
    assert [s for s, _ in rewards(out, PENDULUM_NAME)] == [0, 500, 1000, 1500, 2000]  # none lost, none twice
    assert same_run(out, pendulum_baseline, PENDULUM_NAME)


@pytest.mark.slow
def test_stops_in_the_first_evaluation_and_in_a_resumed_one_resume_bit_for_bit(pendulum_baseline, tmp_path):
    """TERM inside the untrained policy's evaluation (the step-0 checkpoint comes before it); then INT inside
    the evaluation of step 1000, twice; then the run to its end."""
    out = str(tmp_path / "run")
    r = run_cli(*PENDULUM, "--out", out, signal_at="TERM@step:0#2")
    assert r.returncode == 143 and checkpoint_step(out, PENDULUM_NAME) == 0
    assert "Average Reward" not in r.stdout and record(out, PENDULUM_NAME)["status"] == "stopped"
    for _ in range(2):
        r = run_cli(*PENDULUM, "--out", out, "--resume", signal_at="INT@step:1000#2")
        assert r.returncode == 130 and "# stopped by SIGINT at step 1000;" in r.stdout, r.stderr
    r = run_cli(*PENDULUM, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert same_run(out, pendulum_baseline, PENDULUM_NAME)


@pytest.mark.slow
def test_a_stop_mid_episode_on_pybullet_resumes_from_the_checkpoint_bit_for_bit(tmp_path):
    """The Ant mid-episode at step 1300 with no evaluation since step 0: the run ends there and goes on from
    its step-0 checkpoint, in a fresh env as the uninterrupted run had."""
    flags = [*TINY, "--max_timesteps", "3500", "--start_timesteps", "1000", "--eval_freq", "2500"]
    whole, out = str(tmp_path / "whole"), str(tmp_path / "run")
    assert run_cli(*flags, "--out", whole).returncode == 0
    r = run_cli(*flags, "--out", out, signal_at="TERM@step:1300")
    assert r.returncode == 143 and "# stopped by SIGTERM at step 1300;" in r.stdout, r.stderr
    assert checkpoint_step(out) == 0
    r = run_cli(*flags, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "# resumed at step 0 from" in r.stdout and "not bit-identical" not in r.stdout
    assert same_run(out, whole)
