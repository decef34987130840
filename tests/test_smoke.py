"""The smoke run: the paper's env and network, a tiny number of steps, every output checked."""

import dataclasses
import os
import re

import numpy as np
import torch

import td3_ant
from conftest import csv_rows, record, run_cli


def test_smoke_run_prints_the_papers_lines_and_writes_its_files(out):
    r = run_cli(
        "--max_timesteps",
        "2000",
        "--start_timesteps",
        "1000",
        "--eval_freq",
        "1000",
        "--eval_episodes",
        "1",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    assert re.search(r"^Total Timesteps: \d+ Episode Num: \d+ Reward: -?\d+\.\d{6}$", r.stdout, re.M)
    evals = re.findall(
        r"^-{39}\nAverage Reward over the Evaluation Step: (-?\d+\.\d{6})\n-{39}\n"
        r"Progress: (\d+)/2000 steps .* steps/s \| ETA",
        r.stdout,
        re.M,
    )
    assert [int(step) for _, step in evals] == [0, 1000, 2000]
    assert "argv[0]" not in r.stdout  # pybullet's C-level chatter stays out of the log
    rows = csv_rows(out)
    assert [int(x["timesteps"]) for x in rows] == [0, 1000, 2000]
    assert [f"{float(x['avg_reward']):.6f}" for x in rows] == [v for v, _ in evals]
    npy = np.load(os.path.join(out, "results", "TD3_AntBulletEnv-v0_0.npy"))
    np.testing.assert_array_equal(npy, [float(x["avg_reward"]) for x in rows])
    run = record(out)  # what the tools read
    assert (run["format"], run["status"], run["steps"], run["evaluations"]) == (
        "td3_ant-run-v2",
        "finished",
        2000,
        3,
    )
    assert run["last_evaluation"] == {
        k: float(v) if k != "timesteps" else int(v) for k, v in rows[-1].items()
    }
    cfg = dataclasses.asdict(
        td3_ant.Config(max_timesteps=2000, start_timesteps=1000, eval_freq=1000, eval_episodes=1, out=out)
    )
    assert run["config"] == {k: list(v) if k == "hidden" else v for k, v in cfg.items() if k != "resume"}
    assert run["libraries"]["torch"] == torch.__version__ and run["checkpoint"] == 2000
    cpu = run["cpu"]
    ids = f"{cpu['vendor']} family {cpu['family']} model {cpu['model']} stepping {cpu['stepping']}"
    assert f"# cpu: {cpu['model_name']} ({ids}, {' '.join(cpu['flags'])}); torch CPU capability " in r.stdout
    with open(os.path.join(out, "results", "TD3_AntBulletEnv-v0_0.log")) as f:
        assert f.read().count("Average Reward over the Evaluation Step") == 3
    prefix = os.path.join(out, "models", "TD3_AntBulletEnv-v0_0")
    for suffix in ("_actor.pth", "_critic.pth", "_actor_optimizer.pth", "_critic_optimizer.pth"):
        assert os.path.getsize(prefix + suffix) > 0

    # the saved actor loads into a network and acts with the env's shapes, inside the bounds
    actor = torch.load(prefix + "_actor.pth")
    assert actor["l1.weight"].shape == (400, 28) and actor["l3.weight"].shape == (8, 300)
    critic = torch.load(prefix + "_critic.pth")
    assert critic["l1.weight"].shape == (400, 36) and critic["l6.weight"].shape == (1, 300)
    env, obs = td3_ant.fresh_env("AntBulletEnv-v0", 0)
    one = torch.ones(8)
    action = td3_ant.actor_forward(actor, torch.as_tensor(obs).unsqueeze(0), one, 0 * one)[0]
    assert action.shape == env.action_space.shape and bool((action.abs() <= 1).all())
    env.step(action.numpy())
    env.close()


def test_help_shows_table_1_defaults():
    r = run_cli("--help")
    assert r.returncode == 0
    blocks = {b.split()[0]: " ".join(b.split()) for b in r.stdout.split("\n  --")[1:]}
    for flag, default in (
        ("--start_timesteps", "10000"),
        ("--eval_freq", "5000"),
        ("--max_timesteps", "500000"),
        ("--expl_noise", "0.1"),
        ("--batch_size", "100"),
        ("--discount", "0.99"),
        ("--tau", "0.005"),
        ("--noise_clip", "0.5"),
        ("--buffer_size", "1000000"),
        ("--lr", "0.001"),
    ):
        assert blocks[flag[2:]].endswith(f"(default: {default})"), blocks[flag[2:]]
