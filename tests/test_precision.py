"""--precision bf16: the same update as fp32 within bfloat16's rounding; fp32 stays the default; a bf16
run resumes exactly, keeps its precision, and watch.py finds it."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import td3_ant
from conftest import PENDULUM, PENDULUM_NAME, ROOT, log_lines, made_once, rewards, run_cli, same_run

NAME = PENDULUM_NAME


def agent(precision):
    torch.manual_seed(0)
    cfg = td3_ant.Config(precision=precision)
    return td3_ant.TD3(28, 8, -np.ones(8), np.ones(8), cfg)


def test_bf16_updates_stay_close_to_fp32_from_the_same_weights_and_batches():
    fp32, bf16 = agent("fp32"), agent("bf16")
    start = fp32.critic.flat.clone()
    assert torch.equal(start, bf16.critic.flat)  # the same initial weights
    gen = torch.Generator().manual_seed(1)
    for u in range(6):
        s, a, s2 = (
            torch.randn(100, 28, generator=gen),
            torch.rand(100, 8, generator=gen) * 2 - 1,
            torch.randn(100, 28, generator=gen),
        )
        r, nd = torch.randn(100, 1, generator=gen), torch.ones(100, 1)
        losses = []
        for ag in (fp32, bf16):
            torch.manual_seed(10 + u)  # the same target-policy noise
            losses.append(ag.update(td3_ant.Batch(s, a, r, nd, s2))["critic_loss"].item())
        # bfloat16 keeps 8 bits of mantissa (relative rounding 2^-8 = 0.4% per product): the loss agrees to 5%
        assert abs(losses[1] - losses[0]) <= 0.05 * abs(losses[0]), losses
    for name in ("actor", "critic"):
        moved32 = getattr(fp32, name).flat - (start if name == "critic" else agent("fp32").actor.flat)
        moved16 = getattr(bf16, name).flat - (start if name == "critic" else agent("fp32").actor.flat)
        # Adam's steps of lr = 1e-3 each: the same direction and size, within bfloat16's rounding of the gradients
        cos = torch.nn.functional.cosine_similarity(moved32, moved16, dim=0).item()
        assert cos > 0.9 and bool(moved16.abs().max() > 0), (name, cos)
    assert not torch.equal(fp32.critic.flat, bf16.critic.flat)  # bf16 really computed in bfloat16


def test_only_the_middle_layers_compute_in_bfloat16():
    p = td3_ant.in_precision(agent("bf16").critic.params, torch.bfloat16)
    middle = {k for k in p if k.startswith(("l2.", "l5."))}
    assert middle == {"l2.weight", "l2.bias", "l5.weight", "l5.bias"}
    assert {k for k, v in p.items() if v.dtype == torch.bfloat16} == middle  # first and last layers: fp32
    assert td3_ant.in_precision(agent("fp32").critic.params, torch.float32) is not None
    assert td3_ant.Config().precision == "fp32"


@pytest.fixture(scope="session")
def bf16_run(tmp_path_factory):
    def make(folder):
        out = os.path.join(folder, "run")
        r = run_cli(*PENDULUM, "--precision", "bf16", "--out", out)  # it evaluates in bf16 too
        assert r.returncode == 0, r.stderr
        return out

    return made_once(tmp_path_factory, "bf16", make)


@pytest.mark.slow
def test_a_sigkilled_bf16_run_refuses_an_fp32_resume_and_resumes_as_the_uninterrupted_bf16_run(
    bf16_run, tmp_path
):
    out = str(tmp_path / "run")
    assert (
        run_cli(*PENDULUM, "--precision", "bf16", "--out", out, signal_at="KILL@step:1400").returncode == -9
    )
    st = td3_ant.read_checkpoint(os.path.join(out, "checkpoints", NAME, "state.pt"))
    assert (
        0 < st["run"]["t"] < 1400 and st["config"]["precision"] == "bf16"
    )  # resumes from a periodic checkpoint
    r = run_cli(*PENDULUM, "--precision", "fp32", "--out", out, "--resume")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "--precision is 'fp32' but the run under --out has 'bf16'" in r.stderr
    r = run_cli(*PENDULUM, "--out", out, "--resume")  # no --precision: the checkpoint's bf16
    assert r.returncode == 0, r.stderr
    assert f"# resumed at step {st['run']['t']} from" in r.stdout
    assert same_run(out, bf16_run, NAME)
    assert len(set(reward for _, reward in rewards(out, NAME))) > 1 and log_lines(out, NAME)


def watch(*args):
    cmd = [sys.executable, os.path.join(ROOT, "tools", "watch.py"), *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.mark.slow
def test_watch_finds_a_runs_bf16_by_itself_and_averages_its_last_evaluation(bf16_run):
    last = rewards(bf16_run, NAME)[-1][1]  # the models/ files hold the weights of the last evaluation
    r = watch("--out", bf16_run, "--env", "Pendulum-v1", "--eval_episodes", "1")
    assert r.returncode == 0, r.stderr
    assert r.stdout == f"Average Reward over the Evaluation Step: {float(last):.6f} (1 episodes)\n"
    r = watch("--out", bf16_run, "--env", "Pendulum-v1", "--eval_episodes", "1", "--precision", "fp32")
    assert r.returncode == 0 and r.stdout.split()[6] != f"{float(last):.6f}", r.stdout  # fp32 acts otherwise
