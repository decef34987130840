"""The run record results/<run>.json: the tools (sweep.py, plot_results.py, watch.py) read it and not the log,
and a run made before records (the committed 5e5 runs) still reads from its CSV and log."""

import os
import shutil

import plot_results
import sweep
import td3_ant
import watch
from conftest import ROOT, record
from plumbing import read_record

RUN = ["--env", "Pendulum-v1", "--max_timesteps", "400", "--start_timesteps", "200", "--eval_freq", "200",
       "--eval_episodes", "1", "--hidden", "8", "8", "--batch_size", "16", "--no-async_eval"]  # fmt: skip
NAME = "TD3_Pendulum-v1_0"


def test_the_tools_read_the_record_not_the_log(tmp_path, capsys):
    out = str(tmp_path / "bf16_seed0")
    assert td3_ant.main([*RUN, "--precision", "bf16", "--out", out]) == 0
    capsys.readouterr()
    os.unlink(os.path.join(out, "results", NAME + ".log"))  # the log is for people: nothing reads it
    made = record(out, NAME)
    assert made["status"] == "finished" and made["config"]["precision"] == "bf16"
    assert watch.run_precision(os.path.join(out, "models", NAME + "_actor.pth")) == "bf16"
    run = plot_results.read_run(out)
    assert (run["target"], run["done"], run["final"]) == (400, True, made["last_evaluation"]["avg_reward"])
    job = sweep.Job("bf16", 0, str(tmp_path), RUN)
    assert job.state() == "finished" and job.steps_done() == 400
    assert "400/400 steps | last evaluation" in job.progress()
    longer = sweep.Job("bf16", 0, str(tmp_path), [*RUN, "--max_timesteps", "600"])
    assert longer.state() == "resume"  # finished at 400, extended to 600: its checkpoint continues


def test_a_run_made_before_records_reads_from_its_csv_and_log(tmp_path):
    committed = os.path.join(ROOT, "results", "runs", "bf16_seed0")
    legacy = read_record(os.path.join(committed, "results", "TD3_AntBulletEnv-v0_0"))
    assert legacy["legacy"] and legacy["config"]["precision"] == "bf16" and legacy["status"] == "finished"
    assert legacy["steps"] == legacy["max_timesteps"] == 500_000
    copy = tmp_path / "bf16_seed0"
    shutil.copytree(os.path.join(committed, "results"), copy / "results")
    assert plot_results.read_run(str(copy))["target"] == 500_000
    assert watch.run_precision(str(copy / "models" / "TD3_AntBulletEnv-v0_0_actor.pth")) == "bf16"
    job = sweep.Job("bf16", 0, str(tmp_path), [])
    assert job.state() == "finished" and job.steps_done() == 500_000
