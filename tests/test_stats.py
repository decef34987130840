"""Training statistics: the train CSV, the Progress line, TensorBoard, and their exactness under resume."""

import os

import numpy as np
import pytest
import torch

import td3_ant
from conftest import PENDULUM, PENDULUM_NAME, log_lines, made_once, rewards, run_cli, train_rows

NAME = PENDULUM_NAME  # the runs here are on Pendulum: 200-step episodes


def test_interval_means_equal_a_direct_recomputation_from_the_same_batches():
    torch.manual_seed(0)
    cfg = td3_ant.Config(hidden=(8, 6))
    agent = td3_ant.TD3(3, 2, -np.ones(2), np.ones(2), cfg)
    buf = td3_ant.ReplayBuffer(3, 2, 64)
    buf.rows[:] = torch.randn(buf.rows.shape)
    buf.count = 64
    stats = td3_ant.TrainStats("")
    critic_losses, actor_losses, q_means = [], [], []
    for _ in range(7):
        batch = buf.sample(16)
        with torch.no_grad():  # Q1(s, a) of this batch with the critic before its step, recomputed here
            q_means.append(
                td3_ant.critic_forward(agent.critic.params, torch.cat((batch.s, batch.a), 1), 0).mean().item()
            )
        returned = agent.update(batch)
        critic_losses.append(returned["critic_loss"].item())
        if "actor_loss" in returned:
            actor_losses.append(returned["actor_loss"].item())
        stats.add(returned)
    means = stats.interval(7)
    expected = {
        "critic_loss": np.mean(critic_losses),
        "actor_loss": np.mean(actor_losses),
        "q_mean": np.mean(q_means),
    }
    assert means == pytest.approx(expected, rel=1e-5)
    assert len(actor_losses) == 3  # every second update
    assert stats.interval(7) == {
        "critic_loss": None,
        "actor_loss": None,
        "q_mean": None,
    }  # a new interval, no update in it yet


def test_an_update_returns_every_statistic_and_only_those():
    """A statistic named in STATISTICS that `update` does not return would log an empty column; one returned
    but not named there would be summed nowhere."""
    cfg = td3_ant.Config(hidden=(8, 6), policy_freq=1)  # an actor step in every update
    agent = td3_ant.TD3(3, 2, -np.ones(2), np.ones(2), cfg)
    buffer = td3_ant.ReplayBuffer(3, 2, 16)
    returned = agent.update(buffer.split(torch.randn(16, buffer.width)))
    assert set(returned) == set(td3_ant.STATISTICS)
    assert all(value.dim() == 0 for value in returned.values())  # 0-d tensors, summed without a sync


def test_a_non_finite_actor_loss_is_named_with_the_steps_since_the_last_check():
    stats = td3_ant.TrainStats("; kept")
    one = torch.tensor(1.0)
    stats.add({"critic_loss": one, "actor_loss": one, "q_mean": one})
    stats.check(101)  # steps up to 101 are finite
    for actor in ({}, {"actor_loss": torch.tensor(float("inf"))}, {"actor_loss": one}):
        stats.add({"critic_loss": one, "q_mean": one} | actor)
    with pytest.raises(td3_ant.DivergedError, match=r"^non-finite actor loss in steps 102-104; kept$"):
        stats.check(104)


@pytest.fixture(scope="session")
def tb_run(tmp_path_factory):
    def make(folder):
        out = os.path.join(folder, "run")
        r = run_cli(*PENDULUM, "--out", out, "--tensorboard")
        assert r.returncode == 0, r.stderr
        return out, r.stdout

    return made_once(tmp_path_factory, "tb", make)


def scalars(out):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(os.path.join(out, "tensorboard", NAME))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_the_train_csv_and_progress_lines_have_one_row_per_evaluation(tb_run):
    out, stdout = tb_run
    rows = train_rows(out, NAME)
    assert [int(r["timesteps"]) for r in rows] == [0, 500, 1000, 1500, 2000]
    assert all(r["critic_loss"] == "" for r in rows[:2])  # no update before step 500
    assert all(float(r["critic_loss"]) >= 0 and r["actor_loss"] and r["q_mean"] for r in rows[2:])
    assert all(float(r["steps_per_s"]) > 0 for r in rows[1:]) and rows[0]["steps_per_s"] == ""
    progress = [x for x in stdout.splitlines() if x.startswith("Progress:")]
    assert len(progress) == 5 and all("| critic loss " in x and "| Q " in x for x in progress[2:])


@pytest.mark.slow
def test_tensorboard_holds_the_csv_and_log_values_at_the_evaluation_and_episode_steps(tb_run):
    out, _ = tb_run
    tags = scalars(out)
    f32 = lambda text: float(np.float32(text))  # an event's scalar is a float32
    assert tags["eval/avg_reward"] == [(s, f32(r)) for s, r in rewards(out, NAME)]
    assert [s for s, _ in tags["eval/avg_reward"]] == [0, 500, 1000, 1500, 2000]
    rows = train_rows(out, NAME)
    for tag, column in COLUMNS.items():
        assert tags[tag] == [(int(r["timesteps"]), f32(r[column])) for r in rows if r[column]], tag
    assert [s for s, _ in tags["losses/critic"]] == [1000, 1500, 2000]  # no update before step 500
    assert [s for s, _ in tags["perf/steps_per_s"]] == [500, 1000, 1500, 2000]
    logged = [x.split() for x in log_lines(out, NAME) if x.startswith("Total Timesteps:")]
    episodes = [(int(x[2]), float(x[-1])) for x in logged]
    assert [s for s, _ in tags["train/episode_return"]] == [s for s, _ in episodes] and episodes
    for (_, got), (_, want) in zip(tags["train/episode_return"], episodes):
        assert abs(got - want) <= 5e-7 + 1.2e-7 * abs(want), (got, want)  # the log's 6 decimals, float32


COLUMNS = {"losses/critic": "critic_loss", "losses/actor": "actor_loss", "q/mean": "q_mean",
           "perf/steps_per_s": "steps_per_s"}  # fmt: skip

# A run's atomic writes come in a fixed order: state.pt and the run record at step 0, then at each evaluation
# 4 model files and the 3 result files, and at each checkpoint its buffer chunk, state.pt and record. The tiny
# Pendulum run's checkpoints are at steps 0, 600 (the episode end after evaluation 500), 1000, 1600 and 2000:
# write 18 is the state.pt of step 600, write 48 the final one. Each kill lands after its checkpoint's
# TensorBoard flush, before the rename.
WRITES = [18, 48]


@pytest.mark.slow
@pytest.mark.parametrize("write", WRITES)
def test_tensorboard_has_each_tag_and_step_once_after_a_sigkill_between_its_flush_and_the_checkpoint(
    tb_run, tmp_path, write
):
    whole, _ = tb_run
    out = str(tmp_path / "run")
    r = run_cli(*PENDULUM, "--out", out, "--tensorboard", signal_at=f"KILL@write:{write}")
    assert r.returncode == -9
    folder = os.path.join(out, "checkpoints", NAME)
    assert [n for n in os.listdir(folder) if n.startswith(".state.pt.tmp")]  # killed inside a state.pt write
    saved = td3_ant.read_checkpoint(os.path.join(folder, "state.pt"))["run"]["t"]
    assert saved == {18: 0, 48: 1600}[write]  # the checkpoint before the one being written
    flushed = scalars(out)
    # the flush before the kill wrote events past the checkpoint resumed from: the resume writes them again
    assert max(s for events in flushed.values() for s, _ in events) > saved
    assert run_cli(*PENDULUM, "--out", out, "--tensorboard", "--resume").returncode == 0
    strip = lambda rows: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in rows]  # noqa: E731
    assert strip(train_rows(out, NAME)) == strip(train_rows(whole, NAME))
    got, want = scalars(out), scalars(whole)
    assert got.keys() == want.keys()
    for tag in want:  # each step once, the same values (steps/s is wall time)
        steps = [s for s, _ in got[tag]]
        assert len(steps) == len(set(steps)) and steps == [s for s, _ in want[tag]], (tag, steps)
        if tag != "perf/steps_per_s":
            assert got[tag] == want[tag], tag
