"""Bad input: one clear line on stderr, exit code 2, no traceback, nothing written."""

import types

import gymnasium as gym
import numpy as np
import pytest
import torch

import td3_ant
from conftest import run_cli


def call(argv, capsys):
    try:
        code = td3_ant.main([str(a) for a in argv])
    except SystemExit as e:  # argparse's errors
        code = e.code
    return code, capsys.readouterr().err


BAD = [
    (["--env", "AntBulletEnv-v9"], "unknown --env 'AntBulletEnv-v9'; did you mean AntBulletEnv-v0"),
    (["--env", "CartPole-v1"], "needs a continuous (Box) action space"),
    (["--env", "Ant-v2"], "--env Ant-v2: ImportError: "),  # registered, its package gone from gymnasium
    (["--max_timesteps", "0"], "--max_timesteps must be positive"),
    (["--start_timesteps", "-5"], "--start_timesteps must be positive"),
    (["--eval_freq", "0"], "--eval_freq must be positive"),
    (["--batch_size", "-1"], "--batch_size must be positive"),
    (["--batch_size", "200", "--buffer_size", "100"], "--batch_size (200) exceeds --buffer_size (100)"),
    (["--expl_noise", "-0.1"], "--expl_noise must be >= 0"),
    (["--policy_noise", "-1"], "--policy_noise must be >= 0"),
    (["--noise_clip", "-0.5"], "--noise_clip must be >= 0"),
    (["--tau", "0"], "--tau must be in (0, 1]"),
    (["--tau", "1.5"], "--tau must be in (0, 1]"),
    (["--discount", "1.01"], "--discount must be in [0, 1]"),
    (["--tau", "abc"], "argument --tau: not a number: 'abc'"),
    (["--max_timesteps", "5e5.5"], "argument --max_timesteps: not a number"),
    (["--batch_size", "2.5"], "argument --batch_size: not a whole number: '2.5'"),
    (["--lr", "nan"], "argument --lr: not a finite number"),
    (["--policy", "SAC"], "argument --policy: invalid choice: 'SAC'"),
    (["--load_model", "/nonexistent/TD3_x"], "--load_model: no actor file /nonexistent/TD3_x_actor.pth"),
    (
        ["--resume", "--load_model", "x"],
        "--resume goes on from the run's checkpoint: --load_model is for a new",
    ),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(argv, message, tmp_path, capsys):
    out = tmp_path / "run"
    code, err = call([*argv, "--out", out], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("td3_ant.py: error: ")
    assert message in err
    assert not out.exists()


def test_the_process_prints_no_traceback():
    for argv in (["--tau", "abc"], ["--env", "Nope-v0"], ["--max_timesteps", "-1"]):
        r = run_cli(*argv, "--out", "/nonexistent/never")
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("td3_ant.py: error: "), r.stderr


def save_pendulum_models(prefix):
    cfg = td3_ant.Config(env="Pendulum-v1")
    td3_ant.save_models(td3_ant.TD3(3, 1, np.array([-2.0]), np.array([2.0]), cfg), prefix)


def test_load_model_of_the_wrong_shapes(tmp_path, capsys):
    prefix = str(tmp_path / "TD3_Pendulum-v1_0")
    save_pendulum_models(prefix)
    code, err = call(["--load_model", prefix, "--out", tmp_path / "run"], capsys)
    assert code == 2 and "l1.weight has shape (400, 3), this env needs (400, 28)" in err
    assert not (tmp_path / "run").exists()
    code, err = call(
        ["--load_model", prefix + "_actor.pth", "--out", tmp_path / "run"], capsys
    )  # the file too
    assert code == 2 and "this env needs (400, 28)" in err and not (tmp_path / "run").exists()


def test_load_model_of_an_optimizer_for_other_shapes(tmp_path, capsys):
    """Adam's own load_state_dict counts parameters, not their sizes: the first step would fail instead."""
    prefix = str(tmp_path / "TD3_Pendulum-v1_0")
    save_pendulum_models(prefix)
    ant = td3_ant.TD3(28, 8, -np.ones(8), np.ones(8), td3_ant.Config())
    ant.critic.grad.fill_(1.0)
    ant.critic_optimizer.step()  # now it holds moments, of the Ant critic's size
    td3_ant.atomic_write(
        prefix + "_critic_optimizer.pth", td3_ant.torch_writer(ant.critic_optimizer.state_dict())
    )
    code, err = call(["--env", "Pendulum-v1", "--load_model", prefix, "--out", tmp_path / "run"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert f"{prefix}_critic_optimizer.pth does not fit (ValueError: its exp_avg has shape" in err
    assert not (tmp_path / "run").exists()


def test_load_model_keeps_the_files_adam_moments_and_this_runs_learning_rate(tmp_path):
    prefix = str(tmp_path / "TD3_Pendulum-v1_0")
    saved = td3_ant.TD3(3, 1, np.array([-2.0]), np.array([2.0]), td3_ant.Config(env="Pendulum-v1", lr=0.5))
    saved.actor.grad.fill_(1.0)
    saved.actor_optimizer.step()
    td3_ant.save_models(saved, prefix)
    cfg = td3_ant.Config(env="Pendulum-v1", lr=1e-4)
    loaded = td3_ant.TD3(3, 1, np.array([-2.0]), np.array([2.0]), cfg)
    td3_ant.load_models(loaded, prefix)
    moments = loaded.actor_optimizer.state_dict()["state"][0]["exp_avg"]
    assert torch.equal(moments, saved.actor_optimizer.state_dict()["state"][0]["exp_avg"])
    assert [group["lr"] for group in loaded.actor_optimizer.param_groups] == [1e-4]


def test_an_env_of_unflat_spaces_or_unbounded_actions_is_refused():
    image = gym.spaces.Box(0, 255, (96, 96, 3), np.uint8)
    box = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    unbounded = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    images_in = types.SimpleNamespace(observation_space=image, action_space=box)
    unbounded_out = types.SimpleNamespace(observation_space=box, action_space=unbounded)
    flat = types.SimpleNamespace(observation_space=box, action_space=box)
    assert "needs flat observations and actions" in td3_ant.space_refusal(images_in)
    assert "needs finite action bounds" in td3_ant.space_refusal(unbounded_out)
    assert td3_ant.space_refusal(flat) == ""


def test_load_model_of_a_file_that_is_not_a_model(tmp_path, capsys):
    prefix = str(tmp_path / "junk")
    (tmp_path / "junk_actor.pth").write_bytes(b"not a torch file")
    code, err = call(["--load_model", prefix, "--out", tmp_path / "run"], capsys)
    assert code == 2 and "cannot read" in err and err.count("\n") == 1


def test_paper_notation_counts_are_accepted():
    cfg, given = td3_ant.config_from_args(["--max_timesteps", "5e5", "--start_timesteps", "1e4"])
    assert (cfg.max_timesteps, cfg.start_timesteps) == (500_000, 10_000)
    assert given == {"max_timesteps": 500_000, "start_timesteps": 10_000}


def test_policy_presets_and_explicit_values():
    td3, _ = td3_ant.config_from_args([])
    assert (td3.twin, td3.policy_noise, td3.policy_freq, td3.buffer_size) == (True, 0.2, 2, 1_000_000)
    ddpg, _ = td3_ant.config_from_args(["--policy", "DDPG"])
    assert (ddpg.twin, ddpg.policy_noise, ddpg.policy_freq) == (False, 0.0, 1)
    mixed, _ = td3_ant.config_from_args(["--policy", "DDPG", "--policy_freq", "2", "--twin"])
    assert (mixed.twin, mixed.policy_noise, mixed.policy_freq) == (True, 0.0, 2)
    assert td3_ant.RunPaths(ddpg).name == "DDPG_AntBulletEnv-v0_0"
