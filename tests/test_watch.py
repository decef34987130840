"""watch.py on a tiny saved run: its average equals the run's evaluation, its GIF, its refusals; and
td3_ant.py --load_model starting a run from saved weights."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image, ImageSequence

import td3_ant
from conftest import ROOT, run_cli

TINY_RUN = ["--max_timesteps", "600", "--start_timesteps", "500", "--eval_freq", "300", "--eval_episodes", "1",
            "--hidden", "16", "16", "--batch_size", "16"]  # fmt: skip


def watch(*args):
    return subprocess.run([sys.executable, os.path.join(ROOT, "tools", "watch.py"), *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)  # fmt: skip


@pytest.fixture(scope="session")
def saved(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("saved") / "run")
    assert run_cli(*TINY_RUN, "--out", out).returncode == 0
    return out


def last_evaluation(out):
    with open(os.path.join(out, "results", "TD3_AntBulletEnv-v0_0.csv")) as f:
        return float(f.read().splitlines()[-1].split(",")[1])


def test_watch_averages_the_saved_actor_as_the_run_evaluated_it(saved):
    r = watch("--out", saved, "--eval_episodes", "1")
    assert r.returncode == 0, r.stderr
    # the models/ files hold the weights of the last evaluation: the same number
    assert r.stdout == f"Average Reward over the Evaluation Step: {last_evaluation(saved):.6f} (1 episodes)\n"


def test_watch_renders_a_gif_of_one_episode(saved, tmp_path):
    gif = str(tmp_path / "ant.gif")
    r = watch("--out", saved, "--video", gif, "--video_steps", "12")
    assert r.returncode == 0, r.stderr
    assert re.fullmatch(
        rf"Return of the rendered episode: -?\d+\.\d{{6}} over 12 steps \(at most 12, video {re.escape(gif)}\)\n",
        r.stdout,
    ), r.stdout
    with Image.open(gif) as im:
        frames = [np.asarray(f.convert("RGB"), dtype=np.float32) for f in ImageSequence.Iterator(im)]
    for frame in frames:  # a rendered scene (floor, sky, ant), not a blank picture: many colours, contrast
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 32 and frame.std() > 10
    for a, b in zip(frames, frames[1:]):  # the ant moves: at least 1% of the pixels change between frames
        assert (a != b).any(axis=2).mean() > 0.01
    assert frames[0].shape == (240, 320, 3) and len(frames) == 4  # every 3rd of 12 steps
    r = watch("--out", saved, "--video", gif, "--video_steps", "12", "--video_every", "6")
    with Image.open(gif) as im:
        shown = (im.n_frames, im.info["duration"])
    assert r.returncode == 0 and shown == (2, 100)  # every 6th of 12 steps: frames 99 ms apart, 100 ms each


@pytest.mark.parametrize("case, message", [
    ("no model", "no actor file"),
    ("not a gif", "--video must name a .gif file"),
    ("no folder", "--video: the folder of"),
    ("other env", "its actor takes 28 inputs and gives 8; this env has 3 and 1"),
    ("junk", "cannot read"),
    ("layers that do not chain", "its layers do not fit together"),
    ("seed out of range", "--seed must be 0 to 2**31 - 1"),
    ("no frames", "--video_every must be 1 to 100, got 0"),
])  # fmt: skip
def test_watch_refuses_bad_input_with_one_line(saved, tmp_path, case, message):
    junk = tmp_path / "junk_actor.pth"
    junk.write_bytes(b"not a torch file")
    sizes = {"l1": (16, 28), "l2": (16, 99), "l3": (8, 16)}  # l2 takes 99 inputs, l1 gives 16
    torch.save({f"{k}.{p}": torch.zeros(s if p == "weight" else s[:1]) for k, s in sizes.items() for p in ("weight", "bias")},
               tmp_path / "odd_actor.pth")  # fmt: skip
    args = {
        "no model": ["--out", tmp_path],
        "not a gif": ["--out", saved, "--video", tmp_path / "a.mp4"],
        "no folder": ["--out", saved, "--video", tmp_path / "no" / "a.gif"],
        "other env": ["--out", saved, "--env", "Pendulum-v1", "--load_model",
                      os.path.join(saved, "models", "TD3_AntBulletEnv-v0_0")],
        "junk": ["--load_model", junk],
        "layers that do not chain": ["--load_model", tmp_path / "odd"],
        "seed out of range": ["--out", saved, "--seed", 2**31],
        "no frames": ["--out", saved, "--video", tmp_path / "a.gif", "--video_every", 0],
    }[case]  # fmt: skip
    r = watch(*args)
    assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("watch.py: error: ") and sorted(os.listdir(tmp_path)) == [
        "junk_actor.pth",
        "odd_actor.pth",
    ]


def test_load_model_starts_a_run_from_all_saved_weights_and_optimizers(saved, tmp_path):
    out = str(tmp_path / "run")
    prefix = os.path.join(saved, "models", "TD3_AntBulletEnv-v0_0")
    # killed as step 1 begins: the step-0 checkpoint holds what --load_model started from
    r = run_cli(*TINY_RUN, "--out", out, "--load_model", prefix, signal_at="KILL@step:1")
    assert r.returncode == -9, r.stderr
    st = td3_ant.read_checkpoint(os.path.join(out, "checkpoints", "TD3_AntBulletEnv-v0_0", "state.pt"))
    assert st["run"]["t"] == 0
    agent, load = st["agent"], lambda part: torch.load(f"{prefix}_{part}.pth", weights_only=True)
    for net in ("actor", "critic"):  # the files' tensors by name, targets copied
        params = load(net)
        for copy in (agent[net], agent[net + "_target"]):
            assert copy.keys() == params.keys() and all(torch.equal(copy[k], v) for k, v in params.items()), (
                net
            )
        files, got = load(net + "_optimizer"), agent[net + "_optimizer"]
        assert files["state"] and got["state"].keys() == files["state"].keys(), net  # Adam had stepped
        for i, moments in files["state"].items():  # step count and both moments, not a fresh Adam
            assert got["state"][i].keys() == moments.keys()
            assert all(torch.equal(got["state"][i][k], v) for k, v in moments.items()), net
        assert got["param_groups"] == files["param_groups"], net
    with open(os.path.join(out, "results", "TD3_AntBulletEnv-v0_0.csv")) as f:
        first = float(f.read().splitlines()[1].split(",")[1])
    assert first == last_evaluation(saved)  # its step-0 evaluation is the loaded actor's
