"""The run record results/<run>.json: the tools (sweep.py, plot_results.py, watch.py) read it and not the log;
every committed run has one, of the current format, with its CPU and libraries as fields."""

import os

import torch

import plot_results
import records
import sweep
import td3_ant
import watch
from conftest import ROOT, cpuinfo, record, run_cli
from records import read_record

RUN = ["--env", "Pendulum-v1", "--max_timesteps", "400", "--start_timesteps", "200", "--eval_freq", "200",
       "--eval_episodes", "1", "--hidden", "8", "8", "--batch_size", "16"]  # fmt: skip
NAME = "TD3_Pendulum-v1_0"


def test_the_tools_read_the_record_not_the_log(tmp_path, capsys):
    out = str(tmp_path / "bf16_seed0")
    assert run_cli(*RUN, "--precision", "bf16", "--out", out).returncode == 0  # native: a command of its own
    os.unlink(os.path.join(out, "results", NAME + ".log"))  # the log is for people: nothing reads it
    made = record(out, NAME)
    assert made["status"] == "finished" and made["config"]["precision"] == "bf16"
    assert watch.run_precision(os.path.join(out, "models", NAME + "_actor.pth")) == "bf16"
    run = plot_results.read_run(out)
    assert (run["target"], run["done"], run["final"]) == (400, True, made["last_evaluation"]["avg_reward"])
    info = cpuinfo()
    family = f"family {info['cpu family']} model {info['model']}"
    capability = made["cpu"]["torch_capability"]  # native here: its own
    assert plot_results.fmt_machines(run) == f"{info['model name']} {family} ({capability})"
    job = sweep.Job("bf16", 0, str(tmp_path), RUN)
    assert job.state() == "finished" and job.steps_done() == 400
    assert "400/400 steps | last evaluation" in job.progress()
    longer = sweep.Job("bf16", 0, str(tmp_path), [*RUN, "--max_timesteps", "600"])
    assert longer.state() == "resume"  # finished at 400, extended to 600: its checkpoint continues


def test_every_committed_run_has_a_record_of_the_current_format_and_a_derived_one_says_so():
    """The runs made before td3_ant.py wrote records have one derived from their CSVs and logs (`derived`)."""
    import glob

    csvs = [p for p in glob.glob(os.path.join(ROOT, "results", "**", "results", "*.csv"), recursive=True)
            if not p.endswith("_train.csv")]  # fmt: skip
    made = [read_record(p[: -len(".csv")]) for p in csvs]
    assert csvs and all(r is not None and r["format"] == td3_ant.RECORD_FORMAT for r in made)
    assert all(
        r.get("cpu") is None or "model_name" in r["cpu"] for r in made
    )  # none: a derived log named none
    assert all(r["config"]["numerics"] in ("portable-v2", "portable-v1", "native") for r in made)
    committed = os.path.join(ROOT, "results", "runs", "bf16_seed0")
    derived = read_record(os.path.join(committed, "results", "TD3_AntBulletEnv-v0_0"))
    assert derived["derived"]["script"].startswith(
        f"td3_ant.py sha256:{derived['script_sha256']}, as its log"
    )
    assert (
        derived["config"]["precision"] == "bf16" and derived["steps"] == derived["max_timesteps"] == 500_000
    )
    assert watch.run_precision(os.path.join(committed, "models", "TD3_AntBulletEnv-v0_0_actor.pth")) == "bf16"
    job = sweep.Job("bf16", 0, os.path.join(ROOT, "results", "runs"), [])
    assert job.state() == "finished" and job.steps_done() == 500_000


def test_the_record_names_the_machine_of_each_stretch_and_a_resume_elsewhere_says_so(tmp_path, capsys):
    """Float results can differ across CPU models: a run continued on another machine adds a stretch to
    `machines`, and its log says it is not necessarily bit-identical."""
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
    assert made["machines"] == [{"from_step": 0, **here}] and made["cpu"] == td3_ant.machine_facts()["cpu"]
    machines, line = resume_to(600)  # the same machine: one stretch
    assert machines == [{"from_step": 0, **here}] and "since the checkpoint" not in line
    other = dict(
        here["cpu"], model_name="Another CPU", family=None, model=None, stepping=None, torch_capability="X"
    )
    machines, line = resume_to(800, lambda saved: saved["run"]["machines"][-1].update(cpu=other))
    assert machines == [{"from_step": 0, **here, "cpu": other}, {"from_step": 600, **here}]
    assert line.endswith("; its cpu changed since the checkpoint, so not necessarily bit-identical")
    expected = f"Another CPU (X) from step 0, {records.cpu_label(here['cpu'], short=True)} from step 600"
    assert plot_results.fmt_machines(plot_results.read_run(out)) == expected
