"""The run record results/<run>.json: the tools (sweep.py, plot_results.py, watch.py) read it and not the log;
the committed runs made before records have one derived from their CSVs and logs."""

import os
import shutil

import torch

import plot_results
import plumbing
import sweep
import td3_ant
import watch
from conftest import ROOT, record, run_cli
from plumbing import read_record

RUN = ["--env", "Pendulum-v1", "--max_timesteps", "400", "--start_timesteps", "200", "--eval_freq", "200",
       "--eval_episodes", "1", "--hidden", "8", "8", "--batch_size", "16", "--no-async_eval"]  # fmt: skip
NAME = "TD3_Pendulum-v1_0"


def test_the_tools_read_the_record_not_the_log(tmp_path, capsys):
    out = str(tmp_path / "bf16_seed0")
    assert run_cli(*RUN, "--precision", "bf16", "--out", out).returncode == 0  # native: its own process
    os.unlink(os.path.join(out, "results", NAME + ".log"))  # the log is for people: nothing reads it
    made = record(out, NAME)
    assert made["status"] == "finished" and made["config"]["precision"] == "bf16"
    assert watch.run_precision(os.path.join(out, "models", NAME + "_actor.pth")) == "bf16"
    run = plot_results.read_run(out)
    assert (run["target"], run["done"], run["final"]) == (400, True, made["last_evaluation"]["avg_reward"])
    info = plumbing.cpu_info()
    family = f"family {info['cpu family']} model {info['model']}"
    capability = made["cpu"]["torch_capability"]  # native here: its own
    assert plot_results.fmt_machines(run) == f"{info['model name']} {family} ({capability})"
    job = sweep.Job("bf16", 0, str(tmp_path), RUN)
    assert job.state() == "finished" and job.steps_done() == 400
    assert "400/400 steps | last evaluation" in job.progress()
    longer = sweep.Job("bf16", 0, str(tmp_path), [*RUN, "--max_timesteps", "600"])
    assert longer.state() == "resume"  # finished at 400, extended to 600: its checkpoint continues


def test_every_committed_run_has_a_record_and_a_derived_one_says_what_it_came_from(tmp_path):
    """The runs made before td3_ant.py wrote records have one derived from their CSVs and logs, once
    (benchmarks/derive_records.py): made again from the same files, it is the same, byte for byte."""
    import glob
    import subprocess
    import sys

    csvs = [
        p
        for p in glob.glob(os.path.join(ROOT, "results", "runs*", "*", "results", "*.csv"))
        if not p.endswith("_train.csv")
    ]
    assert csvs and all(os.path.exists(p[: -len(".csv")] + ".json") for p in csvs)
    committed = os.path.join(ROOT, "results", "runs", "bf16_seed0")
    derived = read_record(os.path.join(committed, "results", "TD3_AntBulletEnv-v0_0"))
    assert derived["derived"]["by"] == "benchmarks/derive_records.py" and derived["status"] == "finished"
    assert derived["derived"]["script"].startswith(
        f"td3_ant.py sha256:{derived['script_sha256']}, as its log"
    )
    assert (
        derived["config"]["precision"] == "bf16" and derived["steps"] == derived["max_timesteps"] == 500_000
    )
    copy = tmp_path / "bf16_seed0"
    shutil.copytree(os.path.join(committed, "results"), copy / "results")
    made = copy / "results" / "TD3_AntBulletEnv-v0_0.json"
    os.unlink(made)
    tool = os.path.join(ROOT, "benchmarks", "derive_records.py")
    assert subprocess.run([sys.executable, tool, str(copy)], capture_output=True).returncode == 0
    assert made.read_bytes() == open(os.path.join(committed, "results", made.name), "rb").read()
    assert plot_results.read_run(str(copy))["target"] == 500_000
    assert watch.run_precision(str(copy / "models" / "TD3_AntBulletEnv-v0_0_actor.pth")) == "bf16"
    job = sweep.Job("bf16", 0, str(tmp_path), [])
    assert job.state() == "finished" and job.steps_done() == 500_000


def test_the_record_names_the_machine_of_each_stretch_and_a_resume_elsewhere_says_so(tmp_path, capsys):
    """Float results can differ across CPU models: a run continued on another machine (or from a checkpoint
    that does not say) adds a stretch to `machines`, and its log says it is not necessarily bit-identical."""
    out = str(tmp_path / "run")
    state = os.path.join(out, "checkpoints", NAME, "state.pt")

    def resume_to(steps, edit=None):
        if edit:
            saved = torch.load(state, weights_only=True)
            edit(saved)
            torch.save(saved, state)
        assert td3_ant.main([*RUN, "--out", out, "--resume", "--max_timesteps", str(steps)]) == 0
        line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("# resumed"))
        return record(out, NAME)["machines"], line

    assert td3_ant.main([*RUN, "--out", out]) == 0
    made = record(out, NAME)
    here = {k: made[k] for k in ("cpu", "libraries", "script_sha256")}
    assert made["machines"] == [{"from_step": 0, **here}] and made["cpu"] == plumbing.cpu_fields()
    label = plumbing.cpu_label(here["cpu"])
    machines, line = resume_to(600)  # the same machine: one stretch
    assert machines == [{"from_step": 0, **here}] and "since the checkpoint" not in line
    machines, line = resume_to(800, lambda saved: saved.pop("machines"))  # a checkpoint that does not say
    assert machines == [{"from_step": 0}, {"from_step": 600, **here}]
    assert f"; cpu 'not recorded' -> {label!r}, libraries 'not recorded' -> " in line
    assert line.endswith(" since the checkpoint, so not necessarily bit-identical")
    machines, line = resume_to(  # a checkpoint of a td3_ant.py that said its CPU in prose, as its log
        1000, lambda saved: saved["machines"][-1].update(cpu="Another CPU; torch CPU capability X")
    )
    assert [m["from_step"] for m in machines] == [0, 600, 800] and machines[-1] == {"from_step": 800, **here}
    assert line.endswith(
        f"; cpu 'Another CPU (model unknown)' -> {label!r} since the checkpoint, so not necessarily bit-identical"
    )
    expected = f"not recorded from step 0, Another CPU (X) from step 600, {plumbing.cpu_label(here['cpu'], short=True)} from step 800"
    assert plot_results.fmt_machines(plot_results.read_run(out)) == expected
    prose = {  # the same machine as a td3_ant-run-v1 checkpoint said it: the log's lines
        "cpu": plumbing.cpu_line(here["cpu"]),
        "libraries": plumbing.library_label(here["libraries"]),
        "torch": here["libraries"]["torch"],
    }
    machines, line = resume_to(1200, lambda saved: saved["machines"][-1].update(prose))
    assert len(machines) == 3 and "since the checkpoint" not in line  # the same CPU: no new stretch
