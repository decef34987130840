"""What the README promises and the other files do not check."""

import contextlib
import io
import os
import re

import numpy as np
import pytest
import torch

import plot_results
import td3_ant
from conftest import ROOT, TINY, csv_rows, record, run_cli


def main_in_process(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = td3_ant.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def test_an_evaluation_that_raises_fails_the_run_its_record_says_why_and_its_checkpoint_is_kept(
    tmp_path, monkeypatch
):
    out = tmp_path / "run"
    argv = ["--env", "Pendulum-v1", "--max_timesteps", "400", "--start_timesteps", "200", "--eval_freq", "200",
            "--batch_size", "4", "--hidden", "4", "3", "--eval_episodes", "1", "--out", out]  # fmt: skip
    calls = []

    def breaks_at_step_200(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("the env broke")
        return evaluate(*args, **kw)

    evaluate = td3_ant.evaluate_policy
    monkeypatch.setattr(td3_ant, "evaluate_policy", breaks_at_step_200)
    with pytest.raises(RuntimeError, match="the env broke"):  # unforeseen: its traceback is kept
        main_in_process(argv)
    made = record(str(out), "TD3_Pendulum-v1_0")
    assert (made["status"], made["reason"], made["checkpoint"]) == (
        "failed",
        "RuntimeError: the env broke",
        0,
    )
    monkeypatch.setattr(td3_ant, "evaluate_policy", evaluate)
    assert main_in_process([*argv, "--resume"])[0] == 0


def test_a_non_finite_action_stops_the_run_with_exit_3():
    run = td3_ant.Run(td3_ant.Config(env="Pendulum-v1"))
    run.t = 41
    try:
        run.finite_action(np.array([np.nan], dtype=np.float32))
    except td3_ant.DivergedError as e:
        assert (
            str(e).startswith("non-finite action at step 42; the last good checkpoint is kept in")
            and e.code == 3
        )
    else:
        raise AssertionError("a NaN action passed")


def test_denormals_are_flushed_where_the_run_computes():
    td3_ant.configure_torch(1)
    assert torch.tensor(1e-39) * torch.tensor(1.0) == 0  # a denormal: flushed to zero


def test_exploration_stays_inside_the_action_bounds_and_uses_all_of_them(tmp_path):
    """Pendulum's torque is in [-2, 2]: random steps and actor + noise are clipped to it, not to tanh's +-1."""
    cfg = td3_ant.Config(env="Pendulum-v1", max_timesteps=400, start_timesteps=200, eval_freq=400, eval_episodes=1,
                         batch_size=16, hidden=(8, 8),
                         save_model=False, out=str(tmp_path), expl_noise=2.0)  # fmt: skip
    run = td3_ant.Run(cfg)
    with contextlib.redirect_stdout(io.StringIO()):
        assert td3_ant.run_training(run) == 0
    actions = run.buffer.split(run.buffer.rows[:400]).a[:, 0]
    for part in (actions[:200], actions[200:]):  # random actions, then actor + noise
        assert part.min() >= -2 and part.max() <= 2 and part.abs().max() > 1.5
    assert (actions[200:].abs() == 2).any()  # the noisy actions were clipped at the bounds


@pytest.mark.slow
def test_no_save_model_writes_no_models_and_wall_seconds_grow(tmp_path):
    out = str(tmp_path / "run")
    assert run_cli(*TINY, "--max_timesteps", "1000", "--out", out, "--no-save_model").returncode == 0
    assert not os.path.exists(os.path.join(out, "models"))
    walls = [r["wall_seconds"] for r in csv_rows(out)]
    assert all(re.fullmatch(r"\d+\.\d{3}", w) for w in walls)
    assert [float(w) for w in walls] == sorted(float(w) for w in walls) and float(walls[-1]) > 0


def test_plot_results_regenerates_the_committed_tables(tmp_path):
    """From HEAD's files alone: a run still going, or a tracked run extended on disk, is not committed."""
    import subprocess

    def git(*args):
        r = subprocess.run(["git", *args], cwd=ROOT, capture_output=True)
        assert r.returncode == 0, r.stderr.decode()
        return r.stdout

    generated = {"docs/results.md": "docs/results.md", "README.md": "README.md",
                 "results/summary.md": "out/summary.md", "results/suite.png": "out/suite.png",
                 "results/suite_training.png": "out/suite_training.png"}  # fmt: skip
    listed = git("ls-tree", "-r", "-z", "--name-only", "HEAD", "--", "results/runs", *generated)
    paths = [p for p in listed.decode().split("\0") if p]
    assert any(p.startswith("results/runs/") for p in paths)
    for path in paths:  # HEAD's version of each file, byte for byte
        os.makedirs(tmp_path / os.path.dirname(path), exist_ok=True)
        (tmp_path / path).write_bytes(git("show", f"HEAD:{path}"))
    committed = {p: (tmp_path / p).read_bytes() for p in generated if p in paths}  # suite.png if in HEAD
    assert set(committed) >= {"docs/results.md", "README.md", "results/summary.md"}
    argv = ["--runs", tmp_path / "results" / "runs", "--out", tmp_path / "out",
            "--readme", tmp_path / "docs" / "results.md", "--readme_main", tmp_path / "README.md"]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        assert plot_results.main([str(a) for a in argv]) == 0
    for path, data in committed.items():
        assert (tmp_path / generated[path]).read_bytes() == data, path


def said(path: str) -> str:
    """A watch.py output file without its "# " lines (the command and the CPU it ran on)."""
    with open(path) as f:
        return "".join(line for line in f if not line.startswith("# "))


def test_each_committed_agent_evaluation_is_its_runs_last_evaluation_and_each_gif_is_linked():
    """watch.py's outputs under results/: <name>_eval.txt is the run's final evaluation (its CSV's last row),
    <name>_video.txt names a GIF that exists; docs/results.md shows the GIF and quotes both numbers."""
    runs = {"ant_td3": ("runs/td3_seed0", "TD3_AntBulletEnv-v0_0")}  # under results/
    for name in os.listdir(os.path.join(ROOT, "results")):
        if m := re.fullmatch(r"suite_(.+)_(eval|video)\.txt", name):
            runs[f"suite_{m[1]}"] = (f"runs/{m[1]}_td3_seed0", f"TD3_{m[1]}_0")
    docs = open(os.path.join(ROOT, "docs", "results.md")).read()
    for name, (folder, run) in runs.items():
        last = float(csv_rows(os.path.join(ROOT, "results", folder), run)[-1]["avg_reward"])
        evaluation = said(os.path.join(ROOT, "results", f"{name}_eval.txt"))
        assert evaluation == f"Average Reward over the Evaluation Step: {last:.6f} (10 episodes)\n", name
        video = re.fullmatch(
            r"Return of the rendered episode: (\S+)( over \d+ steps)? \(.*video (results/\S+\.gif)\)\n",
            said(os.path.join(ROOT, "results", f"{name}_video.txt")),
        )
        assert video, name
        assert os.path.exists(os.path.join(ROOT, video[3])) and f"](../{video[3]})" in docs, video[3]
        assert f"{last:.2f}" in docs and f"{float(video[1]):.2f}" in docs, name
        assert video[2] is None or video[2].removeprefix(" over") in docs, name  # the steps it rendered


def test_each_committed_suite_run_logs_table_1_at_1e6_steps():
    """The suite's runs (<env>_td3_seed<k>): every config line of their logs is Table 1's TD3, fp32, at 1e6."""
    import dataclasses

    folders = [
        f for f in os.listdir(os.path.join(ROOT, "results", "runs")) if re.fullmatch(r".+_td3_seed\d+", f)
    ]
    assert folders
    for folder in folders:
        env, seed = re.fullmatch(r"(.+)_td3_seed(\d+)", folder).groups()
        assert env in plot_results.SUITE_ORDER, folder
        with open(os.path.join(ROOT, "results", "runs", folder, "results", f"TD3_{env}_{seed}.log")) as f:
            lines = [line for line in f if line.startswith("# env=")]
        cfg = td3_ant.Config(env=env, seed=int(seed), max_timesteps=1_000_000, threads=1)
        want = {
            k: str(v) for k, v in dataclasses.asdict(cfg).items() if k not in ("resume", "out", "numerics")
        }
        assert lines, folder
        for line in lines:
            got = dict(re.findall(r"(\w+)=(.*?)(?= \w+=|$)", line[2:].rstrip("\n")))
            assert {k: got.get(k) for k in want} == want, folder
            assert got.get("numerics", "native") == "native", folder  # made before --numerics: natively
