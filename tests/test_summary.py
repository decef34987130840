"""plot_results.py: the statistics it reports, and byte-for-byte reproducible outputs."""

import ast
import glob
import json
import os
import re
import shlex

import numpy as np
import pytest
import scipy.stats

import plot_results
import records
import references


def write_run(root, name, rows, max_timesteps=20, env="AntBulletEnv-v0", seed=0):
    folder = os.path.join(root, name, "results")
    os.makedirs(folder)
    prefix = os.path.join(folder, f"TD3_{env}_{seed}")
    with open(prefix + ".csv", "w") as f:
        f.write("timesteps,avg_reward,wall_seconds\n" + "".join(f"{s},{r},{w}\n" for s, r, w in rows))
    with open(prefix + ".json", "w") as f:  # the record the tools read (no CPU: not recorded)
        json.dump(
            {
                "format": "td3_ant-run-v2",
                "config": {"env": env, "seed": seed, "max_timesteps": max_timesteps},
                "machines": [],
            },
            f,
        )


def write_suite_run(root, env, seed, reward, last=1_000_000, variant="td3"):
    """A run of `sweep.py --envs`: <env>_<variant>_seed<k> of 1e6 steps, evaluated every 5000 to `last`."""
    rows = [(s, reward(s), s / 1000) for s in range(0, last + 1, 5000)]
    write_run(root, f"{env}_{variant}_seed{seed}", rows, 1_000_000, env=env, seed=seed)


def suite_grid(runs):
    hopper = "HopperBulletEnv-v0"
    write_suite_run(runs, hopper, 0, lambda s: s / 1000)
    write_suite_run(runs, hopper, 1, lambda s: 5000.0 if s == 300_000 else 2 * s / 1000)
    write_suite_run(runs, hopper, 2, lambda s: 3000.0, last=600_000)  # running: counted at 5e5, not at 1e6
    write_suite_run(runs, hopper, 0, lambda s: 99999.0, variant="nodelay")  # not TD3: not in the suite's view
    write_suite_run(runs, "Walker2DBulletEnv-v0", 0, lambda s: 1e5, last=100_000)  # running, short of 5e5
    write_suite_run(runs, "HalfCheetahBulletEnv-v0", 0, lambda s: s / 1000 + 0.5)  # one seed: no +- std
    write_suite_run(runs, "AntBulletEnv-v0", 0, lambda s: 7.0)  # the suite's Ant: not the Ant experiment's
    ids = {"family": None, "model": None, "stepping": None}  # a record's fields where the ids are hidden
    cpu = lambda name: {"vendor": "unknown", "model_name": name, **ids, "flags": [], "torch_capability": None}
    one, two = [{"from_step": 0, "cpu": cpu("CPU A")}], [{"from_step": 400_000, "cpu": cpu("CPU B")}]
    again = [{"from_step": 200_000, "cpu": cpu("CPU A"), "script_sha256": "edited"}]  # the same CPU: one
    write_record(runs, hopper, 0, one + again)  # seed 2's record names no CPU: not recorded
    write_record(runs, hopper, 1, one + two)  # continued on another CPU model at step 400,000
    write_train(
        runs,
        hopper,
        0,
        [(5000, "", "", "", ""), *((s, 0.5, -s / 1e4, s / 1e4, 50.0) for s in (10_000, 15_000))],
    )


def write_train(runs, env, seed, rows):
    """Its train CSV: (timesteps, critic_loss, actor_loss, q_mean, steps_per_s); "" where no update ran."""
    with open(
        os.path.join(runs, f"{env}_td3_seed{seed}", "results", f"TD3_{env}_{seed}_train.csv"), "w"
    ) as f:
        f.write(
            "timesteps,critic_loss,actor_loss,q_mean,steps_per_s\n"
            + "".join(",".join(map(str, r)) + "\n" for r in rows)
        )


def write_record(runs, env, seed, machines):
    record = {"format": "td3_ant-run-v2", "config": {"max_timesteps": 1_000_000}, "machines": machines}
    with open(os.path.join(runs, f"{env}_td3_seed{seed}", "results", f"TD3_{env}_{seed}.json"), "w") as f:
        json.dump(record, f)


def suite_main(runs, out, docs="none", readme="none"):
    return plot_results.main(
        ["--runs", runs, "--out", str(out), "--readme", str(docs), "--readme_main", str(readme)]
    )


def test_statistics_and_reproducible_files(tmp_path):
    runs = str(tmp_path / "runs")
    write_run(runs, "td3_seed0", [(0, 1.0, 0.1), (10, 2500.0, 60.0), (20, 2100.0, 120.0)])
    write_run(runs, "td3_seed1", [(0, 3.0, 0.1), (10, 1500.0, 60.0), (20, 1900.0, 90.0)])
    write_run(runs, "ddpg_seed0", [(0, 0.0, 0.1), (10, 800.0, 50.0)])  # still running: 10 of 20 steps
    write_run(runs, "td3_seed2", [(0, 0.0, 0.1)])  # running: listed, not counted in the TD3 mean
    long = [(i, 100.0 * i, 1.0) for i in range(15)] + [(20, 0.0, 2.0)]  # last 10: steps 6..14 and 20
    write_run(runs, "nodelay_seed0", long)
    write_run(runs, "notwin_seed0", [(0, 0.0, 0.1), (10, 1200.0, 50.0), (20, 1100.0, 100.0)])
    readme = tmp_path / "README.md"
    readme.write_text(
        f"intro\n{plot_results.BLOCKS['summary'][0]}\nold\n{plot_results.BLOCKS['summary'][1]}\nrest\n"
    )
    out = str(tmp_path / "out")
    assert (
        plot_results.main(["--runs", runs, "--out", out, "--readme", str(readme), "--readme_main", "none"])
        == 0
    )
    summary = open(os.path.join(out, "summary.md")).read()
    # per run: steps, CPU, wall time, max (step), final, last 10, first step >= 2000
    assert "| td3_seed0 | 20 | not recorded | 0:02:00 | 2500.00 (10) | 2100.00 | 1533.67 | 10 |" in summary
    assert "| td3_seed1 | 20 | not recorded | 0:01:30 | 1900.00 (20) | 1900.00 | 1134.33 | - |" in summary
    assert "| ddpg_seed0 | 10 of 20 steps, unfinished | not recorded | 0:00:50 | 800.00 (10) |" in summary
    assert "| td3_seed2 | 0 of 20 steps, unfinished |" in summary
    # two seeds: each mean's percentile interval runs from one seed's value to the other's; the paper's
    # max (2364.48) lies inside [1900, 2500], its final (2271.71) above [1900, 2100]
    assert (
        "| TD3 (the paper's setting) | 2 (+1 unfinished, not counted) | 2200.00 [1900.00, 2500.00] | "
        "2000.00 [1900.00, 2100.00] | 1334.00 [1134.33, 1533.67] | within noise; below | - | 1/2 runs, step 10 |"
        in summary
    )
    assert (
        "| TD3's mean curve at its maximum (the TD3 paper's convention; +- the sample std there) | 2 | "
        "2000.00 [1500.00, 2500.00] +- 707.11 (step 10) | - | - | within noise | - | - |" in summary
    )
    assert (
        "| DDPG-style (`--policy DDPG`: one critic, no smoothing, no delay) | 0 (all unfinished) | "
        "800.00 [n/a] so far | 800.00 [n/a] so far | 400.00 [n/a] so far | n/a; n/a | "
        "n/a (-1200.00 [n/a]); n/a (-934.00 [n/a]) | 0/1 runs |" in summary
    )  # one seed: no interval, so no verdict; its means less TD3's (2000 and 1334) without one
    assert (
        "| no twin critic (`--no-twin`) | 1 | 1200.00 [n/a] | 1100.00 [n/a] | 766.67 [n/a] | n/a; n/a | "
        "n/a (-900.00 [n/a]); n/a (-567.33 [n/a]) | 0/1 runs |" in summary
    )
    assert (
        "| nodelay_seed0 | 20 | not recorded | 0:00:02 | 1400.00 (14) | 0.00 | 900.00 |" in summary
    )  # (600+...+1400+0)/10
    assert "| the paper (one seed) | 1 | 2364.48 (near step 450,323) | 2271.71 | - | - | - | - |" in summary
    text = readme.read_text()
    assert (
        text.startswith("intro\n") and text.endswith("rest\n") and "old" not in text and "td3_seed1" in text
    )
    from PIL import Image

    assert Image.open(os.path.join(out, "ablations.png")).size == (
        3 * 440,
        340,
    )  # one panel per ablation: 3 here
    first = {
        n: open(os.path.join(out, n), "rb").read() for n in ("summary.md", "ant_td3.png", "ablations.png")
    }
    assert (
        plot_results.main(["--runs", runs, "--out", out, "--readme", str(readme), "--readme_main", "none"])
        == 0
    )
    assert {n: open(os.path.join(out, n), "rb").read() for n in first} == first


def test_no_runs_is_an_error(tmp_path, capsys):
    assert plot_results.main(["--runs", str(tmp_path), "--out", str(tmp_path / "o"), "--readme", "none"]) == 2
    assert "no run CSVs" in capsys.readouterr().err


def run_picture(root, critic_loss, q_mean):
    """plot_results.py --run on a run of 4 evaluations and 3 training intervals; its picture as RGB pixels."""
    write_run(str(root), "td3_seed0", [(0, 1.0, 0.1), (10, 25.0, 6.0), (20, 21.0, 12.0), (30, 30.0, 18.0)])
    prefix = root / "td3_seed0" / "results" / "TD3_AntBulletEnv-v0_0"
    rows = "".join(f"{s},{c},-1.0,{q},100.0\n" for s, c, q in zip((10, 20, 30), critic_loss, q_mean))
    with open(f"{prefix}_train.csv", "w") as f:
        f.write(f"timesteps,critic_loss,actor_loss,q_mean,steps_per_s\n0,,,,\n{rows}")
    assert plot_results.main(["--run", str(root / "td3_seed0")]) == 0
    from PIL import Image

    with Image.open(f"{prefix}.png") as im:
        return np.asarray(im.convert("RGB"))


def changed_columns(a, b):
    columns = np.nonzero((a != b).any(axis=(0, 2)))[0]
    assert len(columns), "the pictures are the same"
    return columns.min(), columns.max()


def test_one_run_picture_draws_its_csvs_evaluations_critic_loss_and_q_in_three_panels(tmp_path):
    base = run_picture(tmp_path / "base", [0.5, 0.3, 0.4], [1.0, 3.0, 2.0])
    assert base.shape == (280, 1300, 3)  # a row of the suite's training figure
    # the panels' frames: the columns of the picture that are dark down most of its height, left to right
    frames = np.nonzero((base.sum(axis=2) < 100).mean(axis=0) > 0.5)[0]
    frames = frames[np.diff(frames, prepend=-2) > 1]  # a frame's line may be two pixels wide
    assert len(frames) == 6, frames
    (_, _), (left2, right2), (left3, right3) = frames.reshape(3, 2)
    # the same values in another order: the same axes and ticks, only the line moves, inside its panel
    loss = run_picture(tmp_path / "loss", [0.4, 0.5, 0.3], [1.0, 3.0, 2.0])
    first, last = changed_columns(base, loss)
    assert left2 < first and last < right2, (first, last)  # the middle panel is the train CSV's critic_loss
    q = run_picture(tmp_path / "q", [0.5, 0.3, 0.4], [3.0, 2.0, 1.0])
    first, last = changed_columns(base, q)
    assert left3 < first and last < right3, (first, last)  # the right panel is its q_mean
    assert plot_results.main(["--run", str(tmp_path / "nothing")]) == 2


def test_the_training_row_titles_its_panels_and_draws_the_critic_loss_on_a_log_axis(tmp_path, monkeypatch):
    """plot_training's row of one run, as `--run` draws it: evaluations, critic loss (log), mean Q1."""
    import matplotlib.figure

    write_run(str(tmp_path), "td3_seed3", [(0, 1.0, 0.1), (10, 25.0, 6.0)], env="HopperBulletEnv-v0", seed=3)
    prefix = tmp_path / "td3_seed3" / "results" / "TD3_HopperBulletEnv-v0_3"
    with open(f"{prefix}_train.csv", "w") as f:
        f.write("timesteps,critic_loss,actor_loss,q_mean,steps_per_s\n0,,,,\n10,0.5,-1.0,2.0,100.0\n")
    drawn = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, path, **kw: drawn.append(fig))
    assert plot_results.main(["--run", str(tmp_path / "td3_seed3")]) == 0
    axes = drawn[0].axes
    name = "td3_seed3 (TD3_HopperBulletEnv-v0_3)"
    titles = ["average evaluation reward", "critic loss", "mean Q1(s, a)"]
    assert [ax.get_title() for ax in axes] == [f"{name}: {title}" for title in titles]
    assert [ax.get_yscale() for ax in axes] == ["linear", "log", "linear"]
    assert list(axes[0].get_lines()[0].get_ydata()) == [1.0, 25.0]  # the CSV's evaluations
    assert axes[0].get_legend().get_texts()[0].get_text() == "seed 3"


def test_a_run_without_a_train_csv_still_plots_its_evaluations(tmp_path):
    write_run(str(tmp_path), "td3_seed0", [(0, 1.0, 0.1), (10, 25.0, 6.0)])
    assert plot_results.main(["--run", str(tmp_path / "td3_seed0")]) == 0
    assert (tmp_path / "td3_seed0" / "results" / "TD3_AntBulletEnv-v0_0.png").exists()


def test_the_suite_tables_at_5e5_and_1e6(tmp_path):
    runs = str(tmp_path / "runs")
    suite_grid(runs)
    docs = tmp_path / "results.md"
    docs.write_text(
        f"intro\n{plot_results.BLOCKS['suite'][0]}\nold\n{plot_results.BLOCKS['suite'][1]}\nrest\n"
    )
    assert suite_main(runs, tmp_path / "out", docs) == 0
    text = docs.read_text()
    # how the tables are made is said above the block, in docs/results.md's own text
    assert text.startswith("intro\n<!-- suite:start -->\n### HalfCheetahBulletEnv-v0\n\n| run | steps |")
    assert text.endswith(" |\n<!-- suite:end -->\nrest\n") and "old" not in text and "99999" not in text
    assert [line for line in text.splitlines() if line.startswith("### ")] == [
        "### HalfCheetahBulletEnv-v0",
        "### HopperBulletEnv-v0",
        "### Walker2DBulletEnv-v0",
        "### AntBulletEnv-v0",
        "### The four tasks against the references",
        "### The four tasks together",
    ]
    table = lambda title: text.split(f"### {title}\n\n")[1].split("\n\n")[0].split("<!--")[0].splitlines()
    assert table("HopperBulletEnv-v0") == [
        "| run | steps | CPU | wall time | 5e5: max (step) | 5e5: final | 5e5: last 10 | 1e6: max (step) | "
        "1e6: final | 1e6: last 10 | first step >= 2000 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        "| td3_seed0 | 1,000,000 | CPU A | 0:16:40 | 500.00 (500,000) | 500.00 | 477.50 | 1000.00 (1,000,000) | "
        "1000.00 | 977.50 | - |",
        "| td3_seed1 | 1,000,000 | CPU A from step 0, CPU B from step 400,000 | 0:16:40 | 5000.00 (300,000) | "
        "1000.00 | 955.00 | 5000.00 (300,000) | 2000.00 | 1955.00 | 300,000 |",
        "| td3_seed2 | 600,000 of 1,000,000 steps, unfinished | not recorded | 0:10:00 | 3000.00 (0) | 3000.00 | "
        "3000.00 | - | - | - | 0 |",
    ]  # the last 10 at 5e5 of seed 0: (455 + 460 + ... + 500) / 10
    assert table("The four tasks against the references") == [
        "| env | steps | td3_ant.py: final | last 10 | georgesung/TD3 (10 seeds, +- std): final | "
        "georgesung/TD3 (10 seeds, +- std): last 10 | stable-baselines3 (3 seeds, +- standard error): final |",
        "|---|---|---|---|---|---|---|",
        "| HalfCheetahBulletEnv-v0 | 5e5 | 500.50 [n/a] (1 seed) | 478.00 [n/a] | 1755 +- 592 (ours: n/a) | "
        "1733 +- 581 (ours: n/a) | - |",  # one seed: no interval, so no verdict
        "| HalfCheetahBulletEnv-v0 | 1e6 | 1000.50 [n/a] (1 seed) | 978.00 [n/a] | 2165 +- 528 (ours: n/a) | "
        "2143 +- 543 (ours: n/a) | 2774 +- 35 (ours: n/a) |",
        # three seeds at 5e5 (the unfinished seed 2 has passed it): the interval spans them, 2121 inside
        "| HopperBulletEnv-v0 | 5e5 | 1500.00 [500.00, 3000.00] (3 seeds, 1 unfinished) | 1477.50 [477.50, 3000.00] | "
        "2121 +- 309 (ours: within noise) | 2126 +- 307 (ours: within noise) | - |",
        # two at 1e6 (seed 2 left out): [1000, 2000], every reference above it
        "| HopperBulletEnv-v0 | 1e6 | 1500.00 [1000.00, 2000.00] (2 seeds, 1 unfinished) | 1466.25 [977.50, 1955.00] | "
        "2431 +- 249 (ours: below) | 2348 +- 244 (ours: below) | 2429 +- 126 (ours: below) |",
        "| Walker2DBulletEnv-v0 | 5e5 | - (0 seeds, 1 unfinished) | - | 1394 +- 459 | 1419 +- 363 | - |",
        "| Walker2DBulletEnv-v0 | 1e6 | - (0 seeds, 1 unfinished) | - | 1392 +- 643 | 1556 +- 409 | 2063 +- 185 |",
        "| AntBulletEnv-v0 | 5e5 | 7.00 [n/a] (1 seed) | 7.00 [n/a] | 1975 +- 597 (ours: n/a) | "
        "1838 +- 640 (ours: n/a) | - |",
        "| AntBulletEnv-v0 | 1e6 | 7.00 [n/a] (1 seed) | 7.00 [n/a] | 2712 +- 222 (ours: n/a) | "
        "2704 +- 237 (ours: n/a) | 3305 +- 43 (ours: n/a) |",
    ]
    assert table("The four tasks together")[2:] == [
        "| georgesung/TD3's mean last 10 at 5e5 | 5 (3 tasks) | 0.317 [n/a] | n/a |",
        "| georgesung/TD3's mean last 10 at 1e6 | 4 (3 tasks) | 0.436 [n/a] | n/a |",
        "| stable-baselines3's mean final at 1e6 (SB3 gives only the final) | 4 (3 tasks) | 0.377 [n/a] | n/a |",
    ]  # a task of one seed leaves the aggregate without an interval; Walker2D has no seed at either budget


def test_the_quarter_tables_average_each_quarter_of_a_run_and_its_last_quarters_training(tmp_path):
    runs = str(tmp_path / "runs")
    suite_grid(runs)
    hopper = "HopperBulletEnv-v0"
    rows = [(750_000, 100.0, 0, 100.0, 50), (755_000, 2.0, 0, 10.0, 50), (1_000_000, 4.0, 0, 20.0, 50)]
    write_train(runs, hopper, 1, rows)  # step 750,000 ends the third quarter: not in the last one
    docs = tmp_path / "results.md"
    docs.write_text(f"{plot_results.BLOCKS['suite'][0]}\n{plot_results.BLOCKS['suite'][1]}\n")
    assert suite_main(runs, tmp_path / "out", docs) == 0
    section = docs.read_text().split("### HopperBulletEnv-v0\n")[1].split("###")[0]
    table = section.split("**Quarter by quarter.**\n\n")[1].split("\n\n")[0].splitlines()
    assert table == [
        "| run | steps 0 to 250,000 | steps 250,000 to 500,000 | steps 500,000 to 750,000 | steps 750,000 to 1,000,000 | "
        "lowest after step 500,000 (step) | critic loss, last quarter | mean Q1, last quarter |",
        "|---|---|---|---|---|---|---|---|",
        "| seed 0 | 127.50 | 377.50 | 627.50 | 877.50 | 505.00 (505,000) | - | - |",  # no updates logged there
        "| seed 1 | 255.00 | 843.00 | 1255.00 | 1755.00 | 1010.00 (505,000) | 3.00 | 15.00 |",  # 5000 at 300k
        "| seed 2 | 3000.00 | 3000.00 | - | - | - | - | - |",  # at 600,000: two quarters, no second half yet
    ]


def test_the_interval_is_scipys_percentile_bootstrap_over_seeds_the_same_each_time():
    sample = [2342.37, 2402.53, 2887.13, 2794.16, 2534.51]  # td3_seed0-4's last 10
    mean, low, high = plot_results.interval([sample])
    assert mean == np.mean(sample) and low < mean < high
    again = scipy.stats.bootstrap(
        (np.array(sample),), np.mean, n_resamples=10_000, method="percentile", rng=np.random.default_rng(0)
    ).confidence_interval
    assert (low, high) == (again.low, again.high)  # the settings docs/results.md states
    assert plot_results.interval([sample]) == (mean, low, high)  # a fresh generator each call
    assert plot_results.interval([[5.0, 5.0, 5.0]]) == (5.0, 5.0, 5.0)  # constant: no spread, no warning
    one = plot_results.interval([[7.0]])  # one seed: nothing to resample
    assert one[0] == 7.0 and np.isnan(one[1]) and np.isnan(one[2])
    assert plot_results.fmt_ci(one) == "7.00 [n/a]" and plot_results.verdict(one, 7.0) == "n/a"
    assert plot_results.fmt_ci((mean, low, high)) == f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def test_a_reference_inside_below_or_above_our_interval_reads_within_noise_above_or_below():
    ci = (2118.96, 1141.76, 2693.72)  # Hopper's finals at 1e6: one seed's fall widens the interval
    assert plot_results.verdict(ci, 2431) == "within noise"  # georgesung/TD3's mean final
    assert plot_results.verdict(ci, 1141.76) == "within noise"  # the ends are inside
    assert plot_results.verdict(ci, 1000) == "above"  # the reference below our interval: ours is above
    assert plot_results.verdict(ci, 3305) == "below"
    assert plot_results.fmt_ref((2431, 249), ci) == "2431 +- 249 (ours: within noise)"
    assert plot_results.fmt_ref((2431, 249)) == "2431 +- 249" and plot_results.fmt_ref(None, ci) == "-"


def test_the_iqm_is_the_25_percent_trimmed_mean_of_every_task_pooled():
    tasks = [[1.0, 2.0, 3.0, 100.0], [4.0, 5.0, -50.0, 6.0]]
    pooled = np.concatenate(tasks)
    assert plot_results.iqm(*map(np.array, tasks)) == scipy.stats.trim_mean(pooled, 0.25) == 3.5
    assert scipy.stats.trim_mean(pooled, 0.25) != np.mean(pooled)  # the outliers are trimmed off


def test_the_aggregates_bootstrap_resamples_seeds_within_each_task_only():
    # each task's seeds agree, the tasks do not: resampled within tasks, every draw pools the same scores
    tasks = [[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0], [4.0, 4.0, 4.0]]
    assert plot_results.interval(tasks, plot_results.iqm) == (2.5, 2.5, 2.5)
    # the same twelve scores resampled as one sample: draws mix the tasks, so the interval opens
    _, low, high = plot_results.interval([np.concatenate(tasks)], plot_results.iqm)
    assert low < 2.5 < high


def test_the_aggregate_normalises_each_seeds_last_10_by_its_tasks_reference(tmp_path):
    runs = str(tmp_path / "runs")
    refs = plot_results.REFERENCES
    for env in plot_results.SUITE_ORDER:  # seeds at 0.5, 1 and 1.5 times georgesung/TD3's mean last 10
        level = refs[env]["fujimoto_last10"][1_000_000][0]
        for seed, scale in enumerate((0.5, 1.0, 1.5)):
            write_suite_run(runs, env, seed, lambda s, v=level * scale: v)
    by_env = plot_results.suite_runs([plot_results.read_run(d) for d in sorted(glob.glob(f"{runs}/*"))])
    found = {(a.label, a.budget): a for a in plot_results.aggregate(by_env)}
    georgesung = found["georgesung/TD3's mean last 10 at 1e6", 1_000_000]
    iqm, low, high = georgesung.ci
    assert (georgesung.runs, georgesung.tasks) == (12, 4) and iqm == pytest.approx(1.0) and low < 1.0 < high
    assert plot_results.verdict((iqm, low, high), 1.0) == "within noise"
    # SB3 gives no last 10: our last 10 over its final, and said so beside it
    sb3 = found["stable-baselines3's mean final at 1e6 (SB3 gives only the final)", 1_000_000].ci[0]
    ratios = [refs[env]["fujimoto_last10"][1_000_000][0] / refs[env]["sb3"][1_000_000][0] for env in refs]
    scores = np.array([[scale * r for scale in (0.5, 1.0, 1.5)] for r in ratios]).ravel()
    assert sb3 == pytest.approx(scipy.stats.trim_mean(scores, 0.25))  # over the same seeds, SB3's final


def test_the_readme_block_and_the_suite_figure_come_with_suite_runs_only(tmp_path, monkeypatch):
    runs = str(tmp_path / "runs")
    write_run(runs, "td3_seed0", [(0, 1.0, 0.1), (10, 2500.0, 60.0), (20, 2100.0, 120.0)])
    readme, plain = tmp_path / "README.md", tmp_path / "plain.md"
    before = f"intro\n{plot_results.BLOCKS['suite-readme'][0]}\nold\n{plot_results.BLOCKS['suite-readme'][1]}\nrest\n"
    readme.write_text(before)
    plain.write_text("no markers\n")
    out = tmp_path / "out"
    assert suite_main(runs, out, readme=readme) == 0
    assert (
        (out / "ant_td3.png").exists() and not (out / "suite.png").exists() and readme.read_text() == before
    )
    suite_grid(runs)
    docs = tmp_path / "docs.md"  # the README's table is the docs' suite table at 1e6
    docs.write_text(f"{plot_results.BLOCKS['suite'][0]}\n{plot_results.BLOCKS['suite'][1]}\n")
    assert suite_main(runs, out, docs, readme) == 0
    lines = readme.read_text().splitlines()
    assert lines[:2] == ["intro", plot_results.BLOCKS["suite-readme"][0]] and lines[-2:] == [
        plot_results.BLOCKS["suite-readme"][1],
        "rest",
    ]
    at_1e6 = [line for line in docs.read_text().splitlines() if " | 1e6 | " in line]
    assert lines[2:4] == [
        "| env | steps | td3_ant.py: final | last 10 | georgesung/TD3 (10 seeds, +- std): final | "
        "georgesung/TD3 (10 seeds, +- std): last 10 | stable-baselines3 (3 seeds, +- standard error): final |",
        "|---|---|---|---|---|---|---|",
    ]
    assert lines[4:8] == at_1e6 and at_1e6[1].startswith(
        "| HopperBulletEnv-v0 | 1e6 | 1500.00 [1000.00, 2000.00]"
    )
    assert lines[8:14] == [
        "",
        "| our last 10 over the reference's mean (not rliable's random-to-reference normalisation) | runs | "
        "IQM [95% interval] | ours against 1 |",
        "|---|---|---|---|",
        "| georgesung/TD3's mean last 10 at 1e6 | 4 (3 tasks) | 0.436 [n/a] | n/a |",
        "| stable-baselines3's mean final at 1e6 (SB3 gives only the final) | 4 (3 tasks) | 0.377 [n/a] | n/a |",
        plot_results.BLOCKS["suite-readme"][1],
    ]  # the tables alone: what they mean is README.md's own text, below the block
    assert "| AntBulletEnv-v0 | 1e6 | - (0 seeds) | - | 2712 +- 222 | 2704 +- 237 | 3305 +- 43 |" in (
        plot_results.readme_markdown({})
    )  # no run yet: the references alone
    from PIL import Image

    assert Image.open(out / "suite.png").size == (2 * 520, 2 * 380)  # four environments, two panels a row
    assert Image.open(out / "suite_training.png").size == (1300, 4 * 280)  # a row of three per environment
    assert suite_main(runs, out, readme=plain) == 0 and plain.read_text() == "no markers\n"
    readme.write_text(before)
    monkeypatch.chdir(tmp_path)  # README.md here: --readme none (sweep.py's runs outside results/) spares it
    assert plot_results.main(["--runs", runs, "--out", str(out), "--readme", "none"]) == 0
    assert readme.read_text() == before


def test_suite_runs_leave_the_ant_outputs_alone_and_every_output_is_reproducible(tmp_path):
    runs = str(tmp_path / "runs")
    write_run(runs, "td3_seed0", [(0, 1.0, 0.1), (10, 2500.0, 60.0), (20, 2100.0, 120.0)])
    write_run(runs, "td3_seed1", [(0, 3.0, 0.1), (10, 1500.0, 60.0), (20, 1900.0, 90.0)])
    write_run(runs, "nodelay_seed0", [(0, 0.0, 0.1), (10, 1200.0, 50.0), (20, 1100.0, 100.0)])
    assert suite_main(runs, tmp_path / "ant") == 0
    suite_grid(runs)
    docs, readme, out = tmp_path / "results.md", tmp_path / "README.md", tmp_path / "both"
    docs.write_text(
        f"{plot_results.BLOCKS['summary'][0]}\n{plot_results.BLOCKS['summary'][1]}\n{plot_results.BLOCKS['suite'][0]}\n{plot_results.BLOCKS['suite'][1]}\n"
    )
    readme.write_text(f"{plot_results.BLOCKS['suite-readme'][0]}\n{plot_results.BLOCKS['suite-readme'][1]}\n")
    assert suite_main(runs, out, docs, readme) == 0
    for name in ("summary.md", "ant_td3.png", "ablations.png"):  # the suite's AntBulletEnv-v0_td3_seed0 too
        assert (out / name).read_bytes() == (tmp_path / "ant" / name).read_bytes(), name
    files = [
        docs,
        readme,
        *(out / f for f in ("suite.png", "suite_iqm.png", "suite_training.png", "summary.md")),
    ]
    first = {p: p.read_bytes() for p in files}
    assert (
        b"### HopperBulletEnv-v0" in first[docs] and b"| HopperBulletEnv-v0 | 1e6 | 1500.00" in first[readme]
    )
    assert suite_main(runs, out, docs, readme) == 0
    assert {p: p.read_bytes() for p in files} == first


def test_the_georgesung_reference_is_recomputed_from_its_curves(tmp_path, capsys):
    """Ten curves per env of 201 evaluations, 0 but two: seed k ends at 100 * k and reads 10 * k near 5e5 (so
    its last 10 average 10 * k and k)."""
    for env in plot_results.SUITE_ORDER:
        for seed in range(10):
            curve = np.zeros(201)
            curve[100], curve[-1] = 10.0 * seed, 100.0 * seed
            np.save(tmp_path / f"TD3_{env}_{seed}.npy", curve)
    assert references.main([str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert (
        lines[1]
        == "HalfCheetahBulletEnv-v0 | 10 | 450 +- 303 (2165 +- 528) | 45 +- 30 (2143 +- 543) | 45 +- 30 (1755 +- 592)"
        " | 4 +- 3 (1733 +- 581) | 0.0 (0)"
    )
    assert len(lines) == 5 and lines[4].startswith("AntBulletEnv-v0 | 10 | 450 +- 303 (2712 +- 222)")
    os.unlink(tmp_path / "TD3_AntBulletEnv-v0_9.npy")
    assert references.main([str(tmp_path)]) == 2
    assert "lacks TD3_AntBulletEnv-v0_<0-9>.npy" in capsys.readouterr().err


def test_the_suite_panel_averages_the_finished_seeds_and_draws_every_seed():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def run(seed, last, reward):
        steps = np.arange(0, last + 1, 5000)
        rewards, done = np.full(len(steps), reward), last == 1_000_000
        return {"seed": seed, "steps": steps, "rewards": rewards, "target": 1_000_000, "done": done}

    fig, ax = plt.subplots()
    runs = [run(0, 1_000_000, 10.0), run(1, 1_000_000, 30.0), run(2, 50_000, 500.0)]
    plot_results.draw_env(ax, "HopperBulletEnv-v0", runs)
    lines = {line.get_label(): line for line in ax.get_lines()}
    mean = lines["TD3: mean of 2 seeds"]
    assert len(mean.get_xdata()) == 201  # not cut at the unfinished seed's last step
    assert set(mean.get_ydata()) == {20.0}  # seed 2 is left out of the mean
    assert len(ax.get_lines()) == 3 + 1 + 1  # every seed faint, the mean, the reference
    # shaded: the 95% bootstrap interval of the mean, which for two seeds runs from one to the other
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert set(band) == {10.0, 30.0}  # not the +- std band (20 +- 14.14)
    assert ax.get_title() == "HopperBulletEnv-v0 (3 seeds, 1 unfinished)"
    plt.close(fig)


def test_the_readme_paper_table_and_verified_line(tmp_path):
    assert plot_results.ant_readme_markdown({}).splitlines() == [
        "| group | seeds | max avg reward | final avg reward | last 10 avg reward | ours against the paper's max; final |",
        "|---|---|---|---|---|---|",
        "| the paper (one seed) | 1 | 2364.48 (near step 450,323) | 2271.71 | - | - |",
    ]  # the docs' Ant table, its first six columns and the rows of the paper and of TD3 (none here)
    verified = tmp_path / "verified.csv"
    cpu = "AMD EPYC (AuthenticAMD family 26 model 2 stepping 1, avx2 fma avx512f avx512_bf16)"
    verified.write_text(
        "date,cpu,run,until,result,seconds\n"
        f'2026-01-01,"{cpu}",results/runs/td3_seed0,20000,identical through step 20000 (51 lines),95\n'
        f'2026-01-01,"{cpu}",results/runs/x_seed1,500,identical through step 500 (9 lines),5\n'
        '2026-01-02,"Intel Xeon (GenuineIntel family 6 model 143 stepping 8, avx2 fma)",results/runs_portable_v1/td3_seed0,20000,differs,90\n'
        '2026-01-03,"AMD EPYC-Rome Processor (emulated: qemu-user 7.2.22, -cpu EPYC-Rome)",results/runs/td3_seed0,5000,identical through step 5000 (23 lines),2000\n'
        f'2026-01-04,"{cpu}",results/runs/td3_seed0,20000,identical through step 20000 (51 lines),97\n'
    )  # the last: td3_seed0 verified again on the same CPU model, said once
    assert records.verified_markdown(str(verified)) == (
        "`verify.py` found runs identical on AMD EPYC family 26 model 2: td3_seed0 to step 20,000, x_seed1 to step "
        "500; AMD EPYC-Rome Processor (emulated: qemu-user 7.2.22, -cpu EPYC-Rome): td3_seed0 to step 5,000; "
        "and a difference on Intel Xeon family 6 model 143: runs_portable_v1/td3_seed0.\n"
    )


def test_bf16_against_fp32_compares_the_finished_seeds_of_both_groups_with_welchs_t():
    def run(v, done=True):
        return {"done": done, "max": v, "final": v - 1, "last_mean": v - 2}

    groups = {"td3": [run(1.0), run(3.0)], "bf16": [run(4.0), run(6.0), run(1e6, done=False)]}
    # both spreads sqrt(2) over two seeds: t = 3 / sqrt(1 + 1), df = 2^2 / (1 + 1); each group resampled on
    # its own, the difference of the means is 1 at the least (1 draw in 16) and 5 at the most: 0 lies below
    said = "[+1.00, +5.00], above (Welch's t 2.12, 2.0 df)"
    assert plot_results.bf16_against_fp32(groups) == [
        "",
        "bf16 (2 seeds) less fp32 (2 seeds), the difference of the group means [its 95% interval] against 0: "
        f"max +3.00 {said}; final +3.00 {said}; last 10 +3.00 {said}.",
    ]
    t = scipy.stats.ttest_ind([4.0, 6.0], [1.0, 3.0], equal_var=False)
    assert (round(t.statistic, 2), round(t.df, 1)) == (2.12, 2.0)  # Welch's t is scipy's
    groups["td3"][1]["done"] = False  # one finished fp32 seed: no spread, no comparison
    assert plot_results.bf16_against_fp32(groups) == []


def ablation_run(value):
    return {"done": True, "reach2000": None, "max": value, "final": value, "last_mean": value}


def test_a_variant_is_read_against_td3_by_the_difference_of_the_two_groups_means():
    td3 = [ablation_run(v) for v in (1900.0, 2000.0, 2100.0, 2200.0, 2300.0)]  # mean 2100
    overlapping = [1800.0, 2050.0]  # its seeds overlap TD3's, its mean lies 175 below
    # read as a fixed number against the variant's interval [1800, 2050], TD3's mean would say "below"
    assert plot_results.verdict(plot_results.interval([overlapping]), 2100.0) == "below"
    # the two-sample difference, each group's seeds resampled on their own, holds 0: within noise
    less = plot_results.interval([overlapping, [r["final"] for r in td3]], plot_results.mean_less)
    assert less[0] == -175.0 and less[1] < 0 < less[2]
    row = plot_results.group_row("variant", [ablation_run(v) for v in overlapping], td3)
    cell = f"within noise ({plot_results.fmt_ci(less, spec='+.2f')})"
    assert row[6] == f"{cell}; {cell}"  # final; last 10
    below = plot_results.group_row("variant", [ablation_run(500.0), ablation_run(700.0)], td3)[6]
    assert below.startswith("below (-1500.00 [") and "; below (-1500.00 [" in below
    above = plot_results.group_row("variant", [ablation_run(3000.0), ablation_run(3200.0)], td3)[6]
    assert above.startswith("above (+1000.00 [")
    head = plot_results.ant_table({})[0]
    assert "| ours less TD3, against 0: final; last 10 |" in head


def test_with_two_or_three_seeds_the_interval_is_their_range_and_the_docs_say_so():
    rng = np.random.default_rng(1)
    for n in (2, 3):  # the lowest seed drawn every time is 1 resample in 4 or 27: more than 2.5%
        for _ in range(5):
            seeds = rng.normal(2000.0, 300.0, n)
            _, low, high = plot_results.interval([seeds])
            assert (low, high) == (pytest.approx(seeds.min()), pytest.approx(seeds.max()))
    seeds = rng.normal(2000.0, 300.0, 5)  # five: no longer the range
    _, low, high = plot_results.interval([seeds])
    assert seeds.min() < low and high < seeds.max()
    from conftest import ROOT

    with open(os.path.join(ROOT, "docs", "results.md")) as f:
        protocol = " ".join(f.read().split("## The protocol")[1].split())
    said = "with 2 or 3 seeds the percentile interval is the range of the seeds, min to max, and its 95% coverage"
    assert said + " is nominal." in protocol
    with open(os.path.join(ROOT, "README.md")) as f:
        readme = " ".join(f.read().split())
    assert (
        "95% bootstrap interval over the seeds, [low, high] (with 2 or 3 seeds, their range: the 95% is nominal)"
        in readme
    )


def test_the_aggregate_says_it_is_a_ratio_to_the_references_mean_in_its_table_and_figure(
    tmp_path, monkeypatch
):
    import matplotlib.figure

    labels = dict(plot_results.NORMALISED_BY)
    sb3 = labels["sb3", plot_results.TOP]
    assert sb3 == "stable-baselines3's mean final at 1e6 (SB3 gives only the final)"
    found = [plot_results.Aggregate(sb3, plot_results.TOP, 12, 4, (0.898, 0.848, 0.936))]
    head, _, row = plot_results.aggregate_table(found)
    assert head.startswith(
        "| our last 10 over the reference's mean (not rliable's random-to-reference normalisation) | runs |"
    )
    assert row == f"| {sb3} | 12 (4 tasks) | 0.898 [0.848, 0.936] | below |"
    drawn = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, path, **kw: drawn.append(fig))
    plot_results.plot_aggregate(found, str(tmp_path / "suite_iqm.png"))
    ax = drawn[0].axes[0]
    assert ax.get_xlabel() == (
        "IQM of our last 10 over the reference's mean\n(a ratio, not rliable's random-to-reference normalisation)"
    )
    assert [t.get_text() for t in ax.get_yticklabels()] == [f"over {sb3}\n(12 runs, 4 tasks)"]


def test_the_readme_reads_hoppers_final_by_its_interval_and_quotes_seed_0s_csv():
    from conftest import ROOT

    prefix = os.path.join(ROOT, "results", "runs", "HopperBulletEnv-v0_td3_seed0", "results")
    final = records.read_csvs(os.path.join(prefix, "TD3_HopperBulletEnv-v0_0"))[0][-1]["avg_reward"]
    with open(os.path.join(ROOT, "README.md")) as f:
        readme = f.read()
    hopper = next(line for line in readme.splitlines() if line.startswith("| HopperBulletEnv-v0 | 1e6 |"))
    assert "| 2431 +- 249 (ours: within noise) | 2348 +- 244 (ours: above) |" in hopper
    said = " ".join(readme.split())
    assert "by the mean alone" not in said
    assert (
        f"By the interval Hopper's final is within noise of georgesung/TD3's, seed 0's final ({final:.2f}) being"
        " one low evaluation; by the last 10 ours is above." in said
    )


def test_the_curve_figures_alt_texts_say_the_band_is_the_bootstrap_interval_over_seeds():
    from conftest import ROOT

    for doc in ("README.md", os.path.join("docs", "results.md")):
        with open(os.path.join(ROOT, doc)) as f:
            alts = dict(re.findall(r"!\[([^\]]*)\]\((?:\.\./)?results/(\w+)\.png\)", f.read())[::-1])
        figures = {name: alt for alt, name in alts.items()}
        wanted = ("ant_td3", "ablations") if doc != "README.md" else ("ant_td3",)
        for name in wanted:
            assert "shaded with its 95% bootstrap interval over seeds" in figures[name], (doc, name)


def test_the_docs_commands_print_the_numbers_they_quote_outside_the_generated_tables(
    tmp_path, monkeypatch, capsys
):
    """docs/results.md's block of commands: each prints numbers its prose quotes (the runs_portable_v1 ones
    and the step-450,000 interval are in no generated table)."""
    from conftest import ROOT

    monkeypatch.chdir(ROOT)
    with open(os.path.join("docs", "results.md")) as f:
        text = f.read()
    prose = " ".join(text.split(plot_results.BLOCKS["suite"][0])[0].split())
    block = text.split("each of these numbers is printed, from the committed CSVs, by:\n\n```\n")[1]
    block = block.split("```")[0]
    snippets = re.findall(r"^PYTHONPATH=tools python -c '\n(.*?)'$", block, re.M | re.S)
    commands = re.findall(r"^python tools/plot_results.py (.*)$", block, re.M)
    assert len(snippets) == 2 and len(commands) == 1
    capsys.readouterr()
    exec(snippets[0], {})
    at_450000 = capsys.readouterr().out.strip()
    assert re.fullmatch(r"\d+\.\d\d \[\d+\.\d\d, \d+\.\d\d\]", at_450000)
    assert f"At step 450,000, where the paper peaked, the five average {at_450000} " in prose
    exec(snippets[1], {})
    cell = r"(max|final|last 10) (\S+ \[[^]]+\]), (within noise|above|below) \((Welch's t [^)]+)\)"
    less = re.findall(cell, capsys.readouterr().out)
    assert [name for name, *_ in less] == ["max", "final", "last 10"]
    for name, ci, where, t in less:
        assert where == "within noise" and f"{name} {ci} ({t})" in prose
    assert "every interval holds 0" in prose
    argv = shlex.split(commands[0])
    argv[argv.index("--out") + 1] = str(tmp_path / "v1")
    assert plot_results.main(argv) == 0
    rows = [line.split(" | ") for line in capsys.readouterr().out.splitlines() if line.startswith("| TD3")]
    (_, seeds, maxima, final, last, *_), (_, _, curve, *_) = rows[:2]
    assert seeds == "5"
    assert f"gave a mean of per-seed maxima of {maxima}, a final of {final} and a last 10 of {last};" in prose
    value, std, step = re.fullmatch(r"(\S+) \[[^]]+\] \+- (\S+) \(step (\S+)\)", curve).groups()
    assert f"by the paper's convention {value} +- {std} at step {step} " in prose


def test_plot_results_is_plain_code_of_at_most_600_lines():
    """No walrus, no named lambda, no chained ternary, no two values assigned on one line, no two statements
    on one line, no `# fmt: skip`; 600 lines at most, none over 110 characters."""
    with open(plot_results.__file__) as f:
        source = f.read()
    lines = source.splitlines()
    assert len(lines) <= 600 and max(map(len, lines)) <= 110
    assert "fmt: skip" not in source
    for node in ast.walk(ast.parse(source)):
        where = getattr(node, "lineno", None)
        assert not isinstance(node, ast.NamedExpr), where
        if isinstance(node, ast.Assign):
            assert not isinstance(node.value, ast.Lambda), where
            assert not (isinstance(node.targets[0], ast.Tuple) and isinstance(node.value, ast.Tuple)), where
        if isinstance(node, ast.IfExp):
            assert not isinstance(node.body, ast.IfExp) and not isinstance(node.orelse, ast.IfExp), where
        for field in ("body", "orelse", "finalbody"):
            statements = getattr(node, field, None)
            if isinstance(statements, list) and statements and isinstance(statements[0], ast.stmt):
                assert len({s.lineno for s in statements}) == len(statements), where


def test_plot_results_run_from_a_checkout_changes_no_tracked_file(tmp_path, monkeypatch):
    """As the tests run it, from the checkout: its defaults write under --out only, never README.md or docs/."""
    import hashlib
    import subprocess

    from conftest import ROOT

    monkeypatch.chdir(ROOT)
    tracked = subprocess.run(["git", "ls-files", "-z"], capture_output=True).stdout.decode().split("\0")
    outputs = [p for p in tracked if p and not p.startswith("results/runs")]  # the runs are its input
    digest = lambda: {
        p: hashlib.sha256(open(p, "rb").read()).hexdigest() for p in outputs if os.path.isfile(p)
    }
    before = digest()
    assert plot_results.main(["--runs", "results/runs", "--out", str(tmp_path / "out")]) == 0
    assert digest() == before
    assert {"summary.md", "ant_td3.png", "suite.png"} <= set(os.listdir(tmp_path / "out"))
