"""Runs survive being killed: exact resume, atomic checkpoints, refusals. Every kill is placed by step or
inside a given write (tests/hooked_td3_ant.py), never by time, and each test checks where it landed."""

import functools
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

import td3_ant
from conftest import (
    PENDULUM,
    PENDULUM_NAME,
    ROOT,
    TINY,
    csv_rows,
    hook_env,
    made_once,
    record,
    rewards,
    run_cli,
    run_main,
    same_run,
)

NAME = "TD3_AntBulletEnv-v0_0"


@pytest.fixture(scope="session")
def baseline(tmp_path_factory):
    """One uninterrupted tiny run; the tests compare against it and copy it."""

    def make(folder):
        out = os.path.join(folder, "run")
        r = run_cli(*TINY, "--out", out)
        assert r.returncode == 0, r.stderr
        with open(os.path.join(out, "results", NAME + ".log")) as f:
            assert f.read() == r.stdout  # the log is what was printed
        return out

    return made_once(tmp_path_factory, "baseline", make)


def same_record(mine, other):
    """Run records alike in all but wall times, the process and the folder."""
    keep = lambda r: {  # noqa: E731
        **{k: v for k, v in r.items() if k not in ("elapsed", "pid", "steps_per_s", "resume_command")},
        "config": {k: v for k, v in r["config"].items() if k != "out"},
        "last_evaluation": {k: v for k, v in r["last_evaluation"].items() if k != "wall_seconds"},
    }
    return keep(mine) == keep(other)


def copy_of(baseline, tmp_path):
    out = str(tmp_path / "run")
    shutil.copytree(baseline, out)
    return out


def digest(folder):
    """Every file of the run but its lock file (which names the last process that held the run)."""
    import hashlib

    h = hashlib.sha256()
    for root, _, files in sorted(os.walk(folder)):
        for name in sorted(f for f in files if not f.endswith(".lock")):
            with open(os.path.join(root, name), "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()


def checkpoint_step(out, name=NAME):
    return td3_ant.read_checkpoint(os.path.join(out, "checkpoints", name, "state.pt"))["run"]["t"]


@pytest.mark.slow
def test_the_same_seed_twice_gives_the_same_csv_and_log(baseline, tmp_path):
    out = str(tmp_path / "again")
    assert run_cli(*TINY, "--out", out).returncode == 0
    assert same_run(out, baseline)
    assert len(rewards(out)) == 5 and len(set(r for _, r in rewards(out))) > 1


def test_a_checkpoint_follows_every_evaluation_at_the_next_episode_end(baseline):
    with open(os.path.join(baseline, "results", NAME + ".log")) as f:
        text = f.read()
    ends = [int(s) for s in re.findall(r"^Total Timesteps: (\d+) ", text, re.M)]
    saved = [int(s) for s in re.findall(r"^# checkpoint at step (\d+) ", text, re.M)]
    expected = sorted(
        {min(e for e in ends if e >= ev) for ev in (500, 1000, 1500) if any(e >= ev for e in ends)}
    )
    expected = [s for s in expected if s < 2000]  # the end of the run has its own final save
    assert saved == expected and saved


@pytest.mark.slow
def test_sigkill_then_resume_is_bit_identical_to_an_uninterrupted_run(baseline, tmp_path):
    """Killed after the periodic checkpoint of step 1162 (the soak below kills before it too)."""
    out, kill_at = str(tmp_path / "run"), 1500
    r = run_cli(*TINY, "--out", out, signal_at=f"KILL@step:{kill_at}")
    assert r.returncode == -9  # killed where it was meant to be
    assert all(step < kill_at for step, _ in rewards(out)) and len(rewards(out)) < 5
    saved = checkpoint_step(out)
    killed = record(out)  # as the last checkpoint left it
    assert (killed["status"], killed["steps"], killed["checkpoint"]) == ("running", saved, saved)
    assert 0 < saved < kill_at  # the periodic checkpoint after evaluation 500
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert f"# resumed at step {saved} from" in r.stdout and "not bit-identical" not in r.stdout
    assert same_run(out, baseline)
    assert same_record(record(out), record(baseline))


@pytest.mark.slow
def test_kill_soak_three_kills_by_step_and_inside_a_write(baseline, tmp_path):
    """3 SIGKILLs, 2 at steps and 1 inside an atomic write of a resumed run, each followed by a resume: the
    end is the uninterrupted run's (a kill inside the step-0 checkpoint has its own test below)."""
    out = str(tmp_path / "run")
    kills = ["KILL@step:789", "KILL@write:9", "KILL@step:1553"]
    landed = 0
    for spec in kills:
        started = os.path.exists(os.path.join(out, "checkpoints", NAME, "state.pt"))
        r = run_cli(*TINY, "--out", out, *(["--resume"] if started else []), signal_at=spec)
        assert r.returncode in (-9, 0), r.stderr
        landed += r.returncode == -9
        if r.returncode == 0:  # a step kill before the checkpoint it resumed from: the run finished
            break
    assert landed == 3
    if record(out)["status"] != "finished":  # the last kill landed
        assert run_cli(*TINY, "--out", out, "--resume").returncode == 0
    assert same_run(out, baseline)


@pytest.mark.slow
def test_the_ring_buffer_wrapping_across_checkpoints_resumes_exactly(tmp_path):
    small = [*PENDULUM, "--buffer_size", "300"]  # wraps about 6 times in 2000 steps
    whole, cut = str(tmp_path / "whole"), str(tmp_path / "cut")
    assert run_cli(*small, "--out", whole).returncode == 0
    assert run_cli(*small, "--out", cut, signal_at="KILL@step:1300").returncode == -9
    assert checkpoint_step(cut, PENDULUM_NAME) == 1000  # the buffer had wrapped at the checkpoint
    assert run_cli(*small, "--out", cut, "--resume", signal_at="KILL@step:1900").returncode == -9
    assert checkpoint_step(cut, PENDULUM_NAME) == 1600
    assert run_cli(*small, "--out", cut, "--resume").returncode == 0
    assert same_run(cut, whole, PENDULUM_NAME)


@pytest.mark.slow
def test_the_checkpoint_keeps_exactly_the_chunk_files_of_its_chunk_list_each_the_rows_since_the_last_save(
    tmp_path,
):
    """Pendulum's episodes end every 200 steps, so each evaluation's checkpoint comes soon after it: five
    saves in 2000 steps, and a ring of 500 rows that the chunks of the later saves overwrite."""
    cfg = td3_ant.Config(env="Pendulum-v1", out=str(tmp_path / "run"), buffer_size=500)
    r = run_cli(*TINY, "--env", cfg.env, "--buffer_size", cfg.buffer_size, "--out", cfg.out)
    assert r.returncode == 0, r.stderr
    paths = td3_ant.RunPaths(cfg)
    st = td3_ant.read_checkpoint(paths.checkpoint)
    periodic = [int(s) for s in re.findall(r"^# checkpoint at step (\d+) ", r.stdout, re.M)]
    assert periodic == [600, 1000, 1600] and st["buffer"]["count"] == 2000
    # each save writes the rows added since the one before that the ring of 500 still holds: at 1600 rows
    # 1100-1599, at 2000 rows 1600-1999; the chunks of 600 and 1000 (rows 100-599, 600-999) are overwritten
    kept = [(1100, 1600), (1600, 2000)]
    assert st["buffer_files"]["chunks"] == kept
    assert sorted(os.listdir(paths.buffer_dir)) == [os.path.basename(paths.chunk(*c)) for c in kept]
    rows = np.concatenate([np.load(paths.chunk(*c)) for c in kept])
    assert rows.shape == (2000 - kept[0][0], 2 * 3 + 1 + 2)  # [s | a | r | not_done | s'] of Pendulum
    # rows of consecutive steps: each s' is the next row's s, but where an episode ends (every 200 steps)
    steps = np.arange(kept[0][0], 2000 - 1)
    within = (steps + 1) % 200 != 0
    assert np.array_equal(rows[:-1, -3:][within], rows[1:, :3][within])


DAY = 86400.0


@pytest.fixture(scope="session")
def resumed_with_two_threads(tmp_path_factory):
    """A run made with --threads 1, SIGKILLed at step 1700 (its periodic checkpoint is at step 1600, the
    episode end after evaluation 1500), its checkpoint's elapsed time put a day on, resumed with --threads 2:
    (out, CSV rows before the kill, the checkpoint resumed from, the resume's stdout)."""

    def make(folder):
        out = os.path.join(folder, "run")
        killed = run_cli(*PENDULUM, "--out", out, "--threads", "1", signal_at="KILL@step:1700")
        assert killed.returncode == -9  # evaluated inline: each CSV row is written at its evaluation step
        before = [(int(r["timesteps"]), float(r["wall_seconds"])) for r in csv_rows(out, PENDULUM_NAME)]
        state = os.path.join(out, "checkpoints", PENDULUM_NAME, "state.pt")
        st = td3_ant.read_checkpoint(state)
        # a day on: a resume that counted from its own start would stay a day below it, at any speed
        st["run"]["elapsed_before"] += DAY
        torch.save(st, state)
        r = run_cli(*PENDULUM, "--out", out, "--threads", "2", "--resume")
        assert r.returncode == 0, r.stderr
        saved = {k: st["run"][k] for k in ("t", "elapsed_before")} | {"threads": st["config"]["threads"]}
        return out, before, saved, r.stdout

    out, before, st, stdout = made_once(tmp_path_factory, "threads", make)
    return out, [tuple(x) for x in before], st, stdout


@pytest.mark.slow
def test_wall_seconds_keep_growing_across_a_sigkill_and_resume(resumed_with_two_threads):
    out, before, st, _ = resumed_with_two_threads
    # every evaluation before the kill was launched before the checkpoint the resume continues from
    assert [s for s, _ in before] == [0, 500, 1000, 1500] and 1500 < st["t"] < 1700
    walls = [(int(r["timesteps"]), float(r["wall_seconds"])) for r in csv_rows(out, PENDULUM_NAME)]
    assert [s for s, _ in walls] == [0, 500, 1000, 1500, 2000] and walls[:4] == before
    assert all(a < b for (_, a), (_, b) in zip(walls, walls[1:]))  # strictly increasing
    # the resumed run counts on from the checkpoint's elapsed time (which comes after the rows before it),
    # not from its own start
    assert walls[4][1] > st["elapsed_before"] and st["elapsed_before"] - DAY > before[-1][1]


@pytest.mark.slow
def test_a_resume_with_another_threads_count_says_it_is_not_bit_identical(resumed_with_two_threads):
    out, _, st, stdout = resumed_with_two_threads
    with open(os.path.join(out, "results", PENDULUM_NAME + ".log")) as f:
        resumed = [x for x in f.read().splitlines() if x.startswith("# resumed at step ")]
    assert st["threads"] == 1 and len(resumed) == 1 and resumed[0] in stdout.splitlines()
    assert resumed[0].startswith(f"# resumed at step {st['t']} from ")
    assert resumed[0].endswith("; to step 2000; saved with --threads 1, so not bit-identical")


@pytest.mark.slow
def test_resume_needs_only_the_run_name_and_out(baseline, tmp_path):
    out = copy_of(baseline, tmp_path)  # made with --hidden 32 32 --batch_size 32: not repeated here
    r = run_cli("--out", out, "--resume", "--max_timesteps", "2500")
    assert r.returncode == 0, r.stderr
    assert [s for s, _ in rewards(out)] == [0, 500, 1000, 1500, 2000, 2500]


@pytest.mark.slow
def test_a_finished_run_can_be_extended(baseline, tmp_path):
    out = copy_of(baseline, tmp_path)
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 0 and "already has 2000 steps" in r.stdout
    r = run_cli(*TINY[2:], "--max_timesteps", "2500", "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "; to step 2500 (extended from 2000)" in r.stdout
    assert rewards(out)[:5] == rewards(baseline) and [s for s, _ in rewards(out)][5:] == [2500]


def test_an_existing_run_is_never_overwritten(baseline, tmp_path):
    out = copy_of(baseline, tmp_path)
    before = digest(out)
    r = run_cli(*TINY, "--out", out)
    assert r.returncode == 2 and "--resume" in r.stderr and "another --out" in r.stderr
    assert digest(out) == before


@pytest.mark.parametrize("change, message", [
    (["--buffer_size", "5000"], "--buffer_size is 5000 but the run under --out has 1000000"),
    (["--hidden", "64", "64"], "--hidden is (64, 64) but the run under --out has (32, 32)"),
    (["--seed", "1"], "no checkpoint at"),
    (["--tau", "0.01"], "--tau is 0.01 but the run under --out has 0.005"),
    (["--max_timesteps", "1000"], "--max_timesteps 1000 is below the run's 2000"),
])  # fmt: skip
def test_resume_refuses_differences(baseline, tmp_path, capsys, change, message):
    out = copy_of(baseline, tmp_path)
    before = digest(out)
    r = run_main(capsys, *TINY, *change, "--out", out, "--resume")
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1
    assert digest(out) == before


DAMAGES = ["truncated", "corrupted", "foreign", "missing chunk", "buffer count", "missing log", "short log"]


@pytest.mark.parametrize("damage", DAMAGES)
def test_a_bad_checkpoint_is_refused_and_nothing_overwritten(baseline, tmp_path, capsys, damage):
    out = copy_of(baseline, tmp_path)
    state = os.path.join(out, "checkpoints", NAME, "state.pt")
    data = open(state, "rb").read()
    if damage == "truncated":
        open(state, "wb").write(data[: len(data) // 2])
    elif damage == "corrupted":
        open(state, "wb").write(data[:100] + bytes(b ^ 0x5A for b in data[100:5000]) + data[5000:])
    elif damage == "foreign":
        torch.save({"model": torch.zeros(3)}, state)
    elif damage == "missing chunk":
        chunks = os.path.join(out, "checkpoints", NAME, "buffer")
        os.unlink(os.path.join(chunks, sorted(os.listdir(chunks))[0]))
    elif damage == "buffer count":  # a count the chunk files do not hold
        saved = torch.load(state, weights_only=True)
        saved["buffer"]["count"] += 10**6
        torch.save(saved, state)
    elif damage == "missing log":
        os.unlink(os.path.join(out, "results", NAME + ".log"))
    else:
        with open(os.path.join(out, "results", NAME + ".log"), "r+") as log:
            log.truncate(10)
    before = digest(out)
    run = (
        run_cli if damage == "missing chunk" else functools.partial(run_main, capsys)
    )  # refused in restore()
    r = run(*TINY, "--out", out, "--resume")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("td3_ant.py: error: --resume:") and r.stderr.count("\n") == 1
    expected = {
        "foreign": f"is not a {td3_ant.CHECKPOINT_FORMAT} checkpoint",
        "missing chunk": "damaged or incomplete",
        "buffer count": "damaged or incomplete (ValueError: the chunk files end at transition",
        "short log": f"the run's log {os.path.join(out, 'results', NAME + '.log')} is shorter than at its",
        "missing log": f"the run's log {os.path.join(out, 'results', NAME + '.log')} is missing",
    }
    assert expected.get(damage, "cannot read") in r.stderr
    assert digest(out) == before


@pytest.mark.slow
def test_divergence_stops_with_exit_3_and_keeps_the_last_good_checkpoint(tmp_path):
    out = str(tmp_path / "run")
    r = run_cli(*TINY, "--lr", "1e30", "--out", out)
    assert r.returncode == 3
    assert re.fullmatch(r"td3_ant.py: diverged: non-finite critic loss in steps 501-5\d\d; "
                        r"the last good checkpoint is kept in .*\n", r.stderr), r.stderr  # fmt: skip
    st = td3_ant.read_checkpoint(os.path.join(out, "checkpoints", NAME, "state.pt"))
    assert st["run"]["t"] <= 500 and all(
        bool(torch.isfinite(v).all()) for v in st["agent"]["critic"].values()
    )
    failed = record(out)
    assert failed["status"] == "failed" and failed["reason"] == r.stderr.split(": diverged: ")[1].strip()
    assert failed["checkpoint"] == st["run"]["t"]


def test_a_disk_error_inside_a_checkpoint_save_keeps_the_previous_checkpoint(
    baseline, tmp_path, monkeypatch, capsys
):
    out = copy_of(baseline, tmp_path)
    folder = os.path.join(out, "checkpoints", NAME)
    before = open(os.path.join(folder, "state.pt"), "rb").read()
    saving = td3_ant.atomic_write

    def full_disk(path, write):
        if not path.endswith("state.pt"):
            return saving(path, write)

        def half_then_fail(f):
            f.write(b"x" * 1000)
            raise OSError(28, "No space left on device")

        saving(path, half_then_fail)

    monkeypatch.setattr(td3_ant, "atomic_write", full_disk)
    code = td3_ant.main([*TINY[2:], "--max_timesteps", "2500", "--out", out, "--resume"])
    err = capsys.readouterr().err
    assert (
        code == 1
        and err.count("\n") == 1
        and f"cannot write {folder}/state.pt: no space left on device" in err
    )
    assert "free space there, then continue with: python td3_ant.py --out " in err
    assert rewards(out)[-1][0] == 2500  # the run got as far as its final save
    assert open(os.path.join(folder, "state.pt"), "rb").read() == before
    assert not [n for n in os.listdir(folder) if ".tmp" in n]  # the half-written temp file is gone


def test_atomic_write_killed_midway_leaves_the_old_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")
    tests = os.path.join(ROOT, "tests")
    code = f"import sys; sys.path.insert(0, {tests!r}); import hooked_td3_ant as h; h.td3_ant.atomic_write({str(path)!r}, lambda f: f.write(b'new'))"
    r = subprocess.run([sys.executable, "-c", code], env=hook_env("KILL@write:1"))
    assert r.returncode == -9
    assert path.read_bytes() == b"old"
    temps = [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    assert len(temps) == 1 and temps[0].read_bytes() == b"new"  # the kill landed between write and rename


@pytest.mark.slow
def test_a_kill_inside_the_first_checkpoint_write_starts_again_cleanly(baseline, tmp_path):
    """Killed while writing its step-0 state, its first write: no checkpoint, no CSV, only a log header; a
    plain rerun starts the run again and gives the uninterrupted run."""
    out = str(tmp_path / "run")
    r = run_cli(*TINY, "--out", out, signal_at="KILL@write:1")
    assert r.returncode == -9
    folder = os.path.join(out, "checkpoints", NAME)
    assert [n for n in os.listdir(folder) if n.startswith(".state.pt.tmp")] and not os.path.exists(
        os.path.join(folder, "state.pt")
    )
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 2 and "no checkpoint at" in r.stderr
    assert run_cli(*TINY, "--out", out).returncode == 0
    assert same_run(out, baseline)


@pytest.mark.slow
def test_results_without_a_checkpoint_are_never_overwritten(baseline, tmp_path):
    """A clone of committed results has CSV and log but no checkpoint: still a run, kept."""
    out = copy_of(baseline, tmp_path)
    shutil.rmtree(os.path.join(out, "checkpoints"))
    before = digest(out)
    r = run_cli(*TINY, "--out", out)
    assert r.returncode == 2 and "a run already exists" in r.stderr
    r = run_cli(*TINY, "--out", out, "--resume")
    assert r.returncode == 2 and "no checkpoint" in r.stderr
    assert digest(out) == before
