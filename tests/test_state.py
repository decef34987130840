"""Each part of a run saves and restores itself (state_dict / load_state_dict, as torch's modules do): every
attribute is in its part's state_dict() or in the part's NOT_STATE, a checkpoint restored into a fresh run
gives back every part's state bit for bit, and a run killed after its updates began resumes exactly."""

import os

import numpy as np
import pytest
import torch

import td3_ant
from conftest import PENDULUM_NAME, run_cli, same_run

# Pendulum with small networks: updates from step 301, evaluations (and checkpoints) every 300 steps
SMALL = dict(env="Pendulum-v1", max_timesteps=700, start_timesteps=300, eval_freq=300, eval_episodes=1)
SMALL |= dict(hidden=(16, 16), batch_size=16, buffer_size=500)  # the ring wraps before the end


def unaccounted(part) -> set:
    """The attributes of `part` in neither its state_dict() nor its NOT_STATE."""
    return set(vars(part)) - set(part.state_dict()) - set(part.NOT_STATE)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A run trained to its end in this process: every attribute its methods set is there."""
    cfg = td3_ant.Config(**SMALL, out=str(tmp_path_factory.mktemp("state")))
    td3_ant.configure_torch(cfg.threads)
    run = td3_ant.Run(cfg)
    assert td3_ant.run_training(run) == 0
    run.log.file = open(run.paths.log, "a")  # open, as in a run: the run's state_dict() holds its offset
    yield run
    run.log.close()


def parts(run) -> dict:
    return td3_ant.checkpoint_parts(run)


def test_every_attribute_is_state_or_named_as_not_state(trained):
    for name, part in parts(trained).items():
        assert unaccounted(part) == set(), f"{name}: add these to its state_dict() or its NOT_STATE"
        named = set(part.NOT_STATE)
        assert not named & set(part.state_dict()), f"{name}: in both its state_dict() and its NOT_STATE"
        assert named <= set(vars(part)), f"{name}: NOT_STATE names what it does not have"


def test_a_new_attribute_that_is_neither_is_named():
    """A learning-rate schedule added to TD3 without its state is caught, by its name."""
    agent = td3_ant.TD3(3, 1, np.array([-2.0]), np.array([2.0]), td3_ant.Config(hidden=(16, 16)))
    assert unaccounted(agent) == set()
    agent.actor_scheduler = torch.optim.lr_scheduler.StepLR(agent.actor_optimizer, step_size=10)
    assert unaccounted(agent) == {"actor_scheduler"}


def same(a, b) -> bool:
    """Equal all the way down: tensors bit for bit (dtype and shape too), containers item by item."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if not (type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape):
            return False
        return torch.equal(a.reshape(-1).view(torch.uint8), b.reshape(-1).view(torch.uint8))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def test_same_compares_bit_for_bit():
    assert same({"w": torch.zeros(2)}, {"w": torch.zeros(2)})
    assert not same({"w": torch.zeros(2)}, {"w": torch.tensor([0.0, 1e-30])})
    assert not same(torch.tensor([0.0]), torch.tensor([-0.0]))  # equal values, not the same bits
    assert not same({"w": torch.zeros(2)}, {"w": torch.zeros(2, dtype=torch.float64)})
    assert not same([1, 2], [1, 2.0]) and not same({"a": 1}, {"b": 1})


def test_a_checkpoint_restored_into_a_fresh_run_gives_back_every_part(trained):
    saved = td3_ant.read_checkpoint(trained.paths.checkpoint)
    fresh = td3_ant.Run(trained.cfg)
    assert not same(fresh.agent.state_dict(), saved["agent"])  # what the test must see restored
    td3_ant.restore(fresh, saved)
    for name in ("agent", "buffer", "buffer_files", "stats"):
        assert same(parts(fresh)[name].state_dict(), saved[name]), name
        assert same(parts(fresh)[name].state_dict(), parts(trained)[name].state_dict()), name
    assert torch.equal(fresh.buffer.rows, trained.buffer.rows)  # from the chunk files
    assert fresh.buffer.count > fresh.buffer.capacity  # the ring had wrapped
    for name in ("t", "episode_num", "machines", "elapsed_before", "log_offset"):
        assert same(getattr(fresh, name), saved["run"][name]), name
    assert same(fresh.history, trained.history) and same(fresh.train_rows, trained.train_rows)
    assert fresh.rng.bit_generator.state == trained.rng.bit_generator.state
    assert torch.equal(torch.get_rng_state(), saved["run"]["rng"]["torch"])
    assert fresh.checkpoint_step == trained.t == trained.cfg.max_timesteps
    assert np.array_equal(fresh.agent.act(np.ones(3)), trained.agent.act(np.ones(3)))


def test_a_run_killed_after_its_updates_began_resumes_exactly(tmp_path):
    """SIGKILL at step 1100, after the checkpoint at step 1000 (an evaluation at an episode's end)."""
    flags = ["--env", "Pendulum-v1", "--max_timesteps", "1200", "--start_timesteps", "500"]
    flags += ["--eval_freq", "500", "--eval_episodes", "1", "--hidden", "32", "32", "--batch_size", "32"]
    whole, cut = str(tmp_path / "whole"), str(tmp_path / "cut")
    assert run_cli(*flags, "--out", whole).returncode == 0
    assert run_cli(*flags, "--out", cut, signal_at="KILL@step:1100").returncode == -9
    state = os.path.join(cut, "checkpoints", PENDULUM_NAME, "state.pt")
    assert td3_ant.read_checkpoint(state)["agent"]["updates"] == 500  # steps 501 to 1000
    resumed = run_cli(*flags, "--out", cut, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert "# resumed at step 1000 from" in resumed.stdout and "not bit-identical" not in resumed.stdout
    assert same_run(cut, whole, PENDULUM_NAME)
