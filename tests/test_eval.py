"""--eval_only and --video on a tiny saved run."""

import os

import pytest
from PIL import Image

from conftest import run_cli

TINY_RUN = [
    "--max_timesteps",
    "600",
    "--start_timesteps",
    "500",
    "--eval_freq",
    "300",
    "--eval_episodes",
    "1",
    "--hidden",
    "16",
    "16",
    "--batch_size",
    "16",
    "--no-async_eval",
]


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("saved") / "run")
    assert run_cli(*TINY_RUN, "--out", out).returncode == 0
    return out


def test_eval_only_evaluates_the_saved_actor(saved):
    r = run_cli(
        "--hidden",
        "16",
        "16",
        "--eval_episodes",
        "1",
        "--out",
        saved,
        "--load_model",
        "default",
        "--eval_only",
    )
    assert r.returncode == 0, r.stderr
    with open(os.path.join(saved, "results", "TD3_AntBulletEnv-v0_0.csv")) as f:
        last = f.read().splitlines()[-1].split(",")
    # the models/ files hold the weights of the last evaluation: eval_only gives the same number
    assert f"Average Reward over the Evaluation Step: {float(last[1]):.6f} (1 episodes)" in r.stdout


def test_video_renders_a_gif_of_the_episode(saved, tmp_path):
    gif = str(tmp_path / "ant.gif")
    r = run_cli(
        "--hidden",
        "16",
        "16",
        "--out",
        saved,
        "--load_model",
        "default",
        "--eval_only",
        "--video",
        gif,
        "--video_steps",
        "12",
    )
    assert r.returncode == 0, r.stderr
    assert "Return of the rendered episode:" in r.stdout
    with Image.open(gif) as im:
        assert im.size == (320, 240) and im.n_frames == 4  # every 3rd of 12 steps


def test_eval_only_without_a_model_is_refused(tmp_path):
    r = run_cli("--out", str(tmp_path), "--load_model", "default", "--eval_only")
    assert r.returncode == 2 and "--load_model: no actor file" in r.stderr and r.stderr.count("\n") == 1


def test_load_model_starts_a_run_from_the_saved_weights(saved, tmp_path):
    out = str(tmp_path / "run")
    prefix = os.path.join(saved, "models", "TD3_AntBulletEnv-v0_0")
    r = run_cli(*TINY_RUN, "--out", out, "--load_model", prefix)
    assert r.returncode == 0, r.stderr
    with open(os.path.join(saved, "results", "TD3_AntBulletEnv-v0_0.csv")) as f:
        last = f.read().splitlines()[-1].split(",")[1]
    with open(os.path.join(out, "results", "TD3_AntBulletEnv-v0_0.csv")) as f:
        first = f.read().splitlines()[1].split(",")[1]
    assert first == last  # its step-0 evaluation is the loaded actor's
