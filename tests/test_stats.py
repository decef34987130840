"""Training statistics: the train CSV, the Progress line, TensorBoard, and their exactness under resume."""

import os

import numpy as np
import pytest
import torch

import td3_ant
from conftest import TINY, run_cli, train_rows

NAME = "TD3_AntBulletEnv-v0_0"


def test_interval_means_equal_a_direct_recomputation_from_the_same_batches():
    torch.manual_seed(0)
    cfg = td3_ant.Config(twin=True, policy_noise=0.2, policy_freq=2, hidden=(8, 6))
    agent = td3_ant.TD3(3, 2, -np.ones(2), np.ones(2), cfg, torch.device("cpu"))
    buf = td3_ant.ReplayBuffer(3, 2, 64, torch.device("cpu"))
    buf.rows[:] = torch.randn(buf.rows.shape)
    buf.count = 64
    stats = td3_ant.TrainStats(torch.device("cpu"), "")
    critic_losses, actor_losses, q_means = [], [], []
    for _ in range(7):
        batch = buf.sample(16)
        with torch.no_grad():  # Q1(s, a) of this batch with the critic before its step, recomputed here
            q_means.append(td3_ant.critic_forward(agent.critic.p, batch[0], 0).mean().item())
        critic, actor, q = agent.update(*batch)
        critic_losses.append(critic.item())
        if actor is not None:
            actor_losses.append(actor.item())
        stats.record(critic, actor, q)
    means = stats.interval(7)
    assert means == pytest.approx((np.mean(critic_losses), np.mean(actor_losses), np.mean(q_means)), rel=1e-5)
    assert len(actor_losses) == 3  # every second update
    assert stats.interval(7) == (None, None, None)  # a new interval, no update in it yet


def test_a_non_finite_actor_loss_is_named_with_the_steps_since_the_last_check():
    stats = td3_ant.TrainStats(torch.device("cpu"), "; kept")
    one = torch.tensor(1.0)
    stats.record(one, one, one)
    stats.check(101)  # steps up to 101 are finite
    for actor in (None, torch.tensor(float("inf")), one):
        stats.record(one, actor, one)
    with pytest.raises(td3_ant.DivergedError, match=r"^non-finite actor loss in steps 102-104; kept$"):
        stats.check(104)


@pytest.fixture(scope="module")
def tb_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("tb") / "run")
    r = run_cli(*TINY, "--out", out, "--tensorboard")
    assert r.returncode == 0, r.stderr
    return out, r.stdout


def scalars(out):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(os.path.join(out, "tensorboard", NAME))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_the_train_csv_and_progress_lines_have_one_row_per_evaluation(tb_run):
    out, stdout = tb_run
    rows = train_rows(out)
    assert [int(r["timesteps"]) for r in rows] == [0, 500, 1000, 1500, 2000]
    assert all(r["critic_loss"] == "" for r in rows[:2])  # no update before step 500
    assert all(float(r["critic_loss"]) >= 0 and r["actor_loss"] and r["q_mean"] for r in rows[2:])
    assert all(float(r["steps_per_s"]) > 0 for r in rows[1:]) and rows[0]["steps_per_s"] == ""
    progress = [x for x in stdout.splitlines() if x.startswith("Progress:")]
    assert len(progress) == 5 and all("| critic loss " in x and "| Q " in x for x in progress[2:])


def test_tensorboard_has_every_tag_at_the_evaluation_and_episode_steps(tb_run):
    out, stdout = tb_run
    tags = scalars(out)
    evals = [0, 500, 1000, 1500, 2000]
    assert [s for s, _ in tags["eval/avg_reward"]] == evals
    for tag in ("losses/critic", "losses/actor", "q/mean"):
        assert [s for s, _ in tags[tag]] == [1000, 1500, 2000], tag
    assert [s for s, _ in tags["perf/steps_per_s"]] == evals[1:]
    episodes = [int(x.split()[2]) for x in stdout.splitlines() if x.startswith("Total Timesteps:")]
    assert [s for s, _ in tags["train/episode_return"]] == episodes


def test_tensorboard_and_train_csv_are_exact_after_sigkill_and_resume(tb_run, tmp_path):
    whole, _ = tb_run
    out = str(tmp_path / "run")
    assert run_cli(*TINY, "--out", out, "--tensorboard", signal_at="KILL@step:1500").returncode == -9
    assert run_cli(*TINY, "--out", out, "--tensorboard", "--resume").returncode == 0
    strip = lambda rows: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in rows]  # noqa: E731
    assert strip(train_rows(out)) == strip(train_rows(whole))
    got, want = scalars(out), scalars(whole)
    assert got.keys() == want.keys()
    for tag in want:  # each step once, the same values (steps/s is wall time)
        assert [s for s, _ in got[tag]] == [s for s, _ in want[tag]], tag
        if tag != "perf/steps_per_s":
            assert got[tag] == want[tag], tag
