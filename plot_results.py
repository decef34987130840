#!/usr/bin/env python3
"""Summarize the committed runs: tables and plots made from their CSVs and logs alone.

    python plot_results.py --run DIR       # one run's evaluations, critic loss and Q: DIR/results/<run>.png
    python plot_results.py                 # reads results/runs/*, writes results/summary.md and the PNGs
    python plot_results.py --readme docs/results.md --readme_main README.md   # and fills their tables

A run is a folder results/runs/<group>_seed<k>/ written by `td3_ant.py --out`; its group is the folder
name without `_seed<k>` ("td3" is the paper's experiment, the others are ablations). A folder
<env>_<variant>_seed<k>/ (`sweep.py --envs`) is a run of the Bullet locomotion suite: its TD3 runs make
results/suite.png, results/suite_training.png (each seed's evaluations, critic loss and Q) and the suite
tables, at 5e5 and 1e6 steps, beside published results. Re-running this on the same files reproduces the
same outputs byte for byte.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import re
import sys

import numpy as np

from plumbing import cpu_label, hms, machine_of_prose, read_csvs, read_record
from sweep import VARIANTS

PAPER = {"max": 2364.48, "max_step": 450323, "final": 2271.71, "after_random": 139.58}
GROUP_TITLES = {name: title for name, (_, title) in VARIANTS.items()}  # sweep.py's variant table
LAST = 10  # evaluations averaged for the "last 10" column: one evaluation alone is noisy (see buffer20k)
MARK_START, MARK_END = "<!-- summary:start -->", "<!-- summary:end -->"
SUITE_START, SUITE_END = "<!-- suite:start -->", "<!-- suite:end -->"  # docs/results.md's suite tables
README_START, README_END = "<!-- suite-readme:start -->", "<!-- suite-readme:end -->"  # README.md's
ANT_START, ANT_END = "<!-- ant-readme:start -->", "<!-- ant-readme:end -->"  # README.md's paper table
VERIFIED_START, VERIFIED_END = (
    "<!-- verified:start -->",
    "<!-- verified:end -->",
)  # README.md's, of verified.csv
SUITE_ORDER = ("HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "AntBulletEnv-v0")
BUDGETS = {500_000: "5e5", 1_000_000: "1e6"}  # the suite's tables at each: the run's CSV cut there
QUARTER = 250_000  # the quarter tables' width: the evaluations at steps in (k * QUARTER, (k + 1) * QUARTER]
# Published TD3 results on the suite, the final evaluation at 1e6 steps, (mean, std) or (value, None):
# - fujimoto: the TD3 author's code (sfujim/TD3) with its defaults, run on pybullet by the fork
#   github.com/georgesung/TD3 (learning_curves/*.npy, 10 seeds: mean +- sample std), also at 5e5 steps;
#   fujimoto_last10: the same seeds' mean of their last 10 evaluations (up to 1e6, and up to 5e5);
# - sb3: the stable-baselines3 documentation's TD3 results (stable-baselines3.readthedocs.io, TD3 page:
#   3 seeds, tuned hyperparameters; its +- is the standard error over the seeds);
# - zoo: rl-baselines3-zoo's benchmark (github.com/DLR-RM/rl-baselines3-zoo, benchmark.md: 1 trained agent).
REFERENCES = {
    "AntBulletEnv-v0": {"fujimoto": {500_000: (1975, 597), 1_000_000: (2712, 222)}, "fujimoto_last10": {500_000: (1838, 640), 1_000_000: (2704, 237)}, "sb3": (3305, 43), "zoo": (3300, None)},
    "HalfCheetahBulletEnv-v0": {"fujimoto": {500_000: (1755, 592), 1_000_000: (2165, 528)}, "fujimoto_last10": {500_000: (1733, 581), 1_000_000: (2143, 543)}, "sb3": (2774, 35), "zoo": (2822, None)},
    "HopperBulletEnv-v0": {"fujimoto": {500_000: (2121, 309), 1_000_000: (2431, 249)}, "fujimoto_last10": {500_000: (2126, 307), 1_000_000: (2348, 244)}, "sb3": (2429, 126), "zoo": (2682, None)},
    "Walker2DBulletEnv-v0": {"fujimoto": {500_000: (1394, 459), 1_000_000: (1392, 643)}, "fujimoto_last10": {500_000: (1419, 363), 1_000_000: (1556, 409)}, "sb3": (2063, 185), "zoo": (2214, None)},
}  # fmt: skip
REFERENCE_SEEDS = 10  # georgesung/TD3's seeds, of which REFERENCES' fujimoto entries are mean and std
REFERENCE_TITLES = {
    "fujimoto": "TD3 author's code on pybullet (georgesung/TD3, 10 seeds)",
    "sb3": "stable-baselines3 docs (3 seeds, tuned; +- is the standard error)",
    "zoo": "rl-baselines3-zoo (1 agent)",
}


def run_csv(folder: str) -> str | None:
    """The evaluation CSV of the run in `folder` (results/<policy>_<env>_<seed>.csv), if it has one."""
    csvs = sorted(
        p for p in glob.glob(os.path.join(folder, "results", "*.csv")) if not p.endswith("_train.csv")
    )
    return csvs[0] if csvs else None


def read_run(folder: str) -> dict | None:
    if (path := run_csv(folder)) is None:
        return None
    csvs = [path]
    evaluations, train = read_csvs(path[:-4])
    rows = [(r["timesteps"], r["avg_reward"], r["wall_seconds"]) for r in evaluations]
    if not rows:
        return None
    record = read_record(csvs[0][:-4]) or {}
    config = record.get("config", {})
    name = os.path.basename(folder.rstrip("/"))
    m = re.fullmatch(r"(.+)_seed(\d+)", name)
    env = os.path.basename(csvs[0])[:-4].split("_", 1)[1].rsplit("_", 1)[0]  # <policy>_<env>_<seed>.csv
    group = m.group(1) if m else name
    steps, rewards, walls = (np.array(x) for x in zip(*rows))
    best = int(np.argmax(rewards))
    reach = np.nonzero(rewards >= 2000)[0]
    target = int(config.get("max_timesteps", steps[-1]))
    return {
        "name": name,
        "env": env,
        "suite": group.startswith(env + "_"),  # sweep.py --envs names its folders <env>_<variant>_seed<k>
        "group": group.removeprefix(env + "_"),
        "seed": int(m.group(2)) if m else 0,
        "steps": steps,
        "rewards": rewards,
        "max": rewards[best],
        "max_step": int(steps[best]),
        "final": rewards[-1],
        "final_step": int(steps[-1]),
        "target": target,
        "last_mean": float(rewards[-LAST:].mean()),
        "reach2000": int(steps[reach[0]]) if len(reach) else None,
        "wall": walls[-1],
        "done": int(steps[-1]) >= target,
        "machines": record.get("machines", []),  # (from_step, cpu, ...) of each stretch; none: not recorded
        "train": train_stats(train),
    }


def train_stats(rows: list[dict]) -> dict:
    """A run's training statistics per evaluation interval with updates (its train CSV's rows)."""
    rows = [r for r in rows if r["critic_loss"] is not None]
    return {
        "steps": np.array([r["timesteps"] for r in rows]),
        **{k: np.array([r[k] for r in rows]) for k in ("critic_loss", "q_mean")},
    }


def ordered(names, known) -> list[str]:
    """`names` in the order of `known`, then the unknown ones sorted."""
    known = list(known)
    return sorted(names, key=lambda n: (known.index(n) if n in known else len(known), n))


def fmt_steps(x) -> str:
    return "-" if x is None else f"{x:,}"


def run_table(runs: list[dict]) -> list[str]:
    out = [
        "| run | steps | max avg reward (step) | final avg reward | last 10 evaluations | first step >= 2000 | wall time |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        state = "" if r["done"] else f" (unfinished, of {r['target']:,})"
        out.append(
            f"| {r['name']} | {r['final_step']:,}{state} | {r['max']:.2f} ({r['max_step']:,}) | "
            f"{r['final']:.2f} | {r['last_mean']:.2f} | {fmt_steps(r['reach2000'])} | {r['wall'] / 60:.1f} min |"
        )
    return out


def finished_or_all(runs: list[dict]) -> list[dict]:
    """Group statistics use the finished runs; a group with none finished uses what there is."""
    return [r for r in runs if r["done"]] or runs


def group_line(title: str, runs: list[dict]) -> str:
    running = len(runs) - sum(r["done"] for r in runs)
    seeds = f"{len(runs) - running}" + (
        f" (+{running} unfinished, not counted)"
        if running and len(finished_or_all(runs)) < len(runs)
        else " (all unfinished)"
        if running
        else ""
    )
    runs = finished_or_all(runs)

    so_far = " so far" if running and not any(r["done"] for r in runs) else ""

    def ms(key):  # one seed has no spread: its value alone
        v = np.array([r[key] for r in runs], dtype=float)
        return (f"{v.mean():.2f} +- {v.std(ddof=1):.2f}" if len(v) > 1 else f"{v[0]:.2f}") + so_far

    reached = [r["reach2000"] for r in runs if r["reach2000"] is not None]
    when = (
        f", step {reached[0]:,}"
        if len(reached) == 1
        else f", mean step {np.mean(reached):,.0f}"
        if reached
        else ""
    )
    return (
        f"| {title} | {seeds} | {ms('max')} | {ms('final')} | {ms('last_mean')} | "
        f"{len(reached)}/{len(runs)} runs{when} |"
    )


def summary_markdown(groups: dict[str, list[dict]]) -> str:
    lines = [
        "Generated by `python plot_results.py` from the CSVs under `results/runs/`: mean +- std (sample std)",
        f'over the finished seeds of each group (one seed: its value). "last {LAST} evaluations" is the mean of a run\'s',
        f"last {LAST} evaluation averages, less noisy than the final one alone. An unfinished run is",
        'marked with the steps it has so far; a group with no finished run shows its unfinished runs\' values "so far".',
        "",
        f"| group | seeds | max avg reward | final avg reward | last {LAST} evaluations | reached 2000 |",
        "|---|---|---|---|---|---|",
        f"| the paper (one seed) | 1 | {PAPER['max']:.2f} (near step {PAPER['max_step']:,}) | {PAPER['final']:.2f} | - | - |",
    ]
    # the paper's setting first, then the other variants in the table's order
    order = ordered(groups, GROUP_TITLES)
    for g in order:
        lines.append(group_line(GROUP_TITLES.get(g, g), groups[g]))
    lines += ["", "Per run:", ""]
    lines += run_table([r for g in order for r in groups[g]])
    td3 = finished_or_all(groups.get("td3", []))
    if len(td3) > 1:
        mean, std, step = mean_curve_max(td3)
        lines += [
            "",
            f"TD3 over {len(td3)} seeds, the TD3 paper's convention (the maximum of the mean curve, sample std "
            f"across seeds at that step): {mean:.2f} +- {std:.2f} at step {step:,}.",
        ]
    lines += bf16_against_fp32(groups)
    first = [r for r in groups.get("td3", []) if len(r["rewards"]) > 2 and r["steps"][2] == 10000]
    if first:
        per_seed = ", ".join(f"seed {r['seed']}: {r['rewards'][2]:.2f}" for r in first)
        lines += [
            "",
            f"After the 1e4 random steps (evaluation at step 10,000, before any update): {per_seed}; "
            f"the paper reports {PAPER['after_random']:.2f}.",
        ]
    return "\n".join(lines) + "\n"


def bf16_against_fp32(groups: dict[str, list[dict]]) -> list[str]:
    """The bf16 seeds' means less fp32's (TD3's), two independent samples of finished seeds, with Welch's t:
    a seed k of one is not a pair of the other's (the runs part once updates begin)."""
    fp32, bf16 = ([r for r in groups.get(g, []) if r["done"]] for g in ("td3", "bf16"))
    if len(fp32) < 2 or len(bf16) < 2:
        return []
    cells = []
    for key, name in (("max", "max"), ("final", "final"), ("last_mean", f"last {LAST}")):
        ours = [r[key] for r in bf16]
        ref = [r[key] for r in fp32]
        t, df = welch(ours, (np.mean(ref), np.std(ref, ddof=1)), n_ref=len(ref))
        cells.append(f"{name} {np.mean(ours) - np.mean(ref):+.2f} (Welch's t {t:.2f}, {df:.1f} df)")
    return [
        "",
        f"bf16 ({len(bf16)} seeds) less fp32 ({len(fp32)} seeds), the group means: {'; '.join(cells)}.",
    ]


def mean_curve_max(runs: list[dict]) -> tuple[float, float, int]:
    """The TD3 paper's convention: the maximum of the mean curve over seeds, the sample std across seeds at
    that step, and the step."""
    n = min(len(r["rewards"]) for r in runs)
    stack = np.stack([r["rewards"][:n] for r in runs])
    best = int(np.argmax(stack.mean(0)))
    return float(stack.mean(0)[best]), float(stack[:, best].std(ddof=1)), int(runs[0]["steps"][best])


def ant_readme_markdown(groups: dict[str, list[dict]]) -> str:
    """README.md's paper table: the paper's maximum and final beside td3_ant.py's seeds (finished ones; while
    none is, those under way, marked so far)."""
    td3 = groups.get("td3", [])
    runs, under_way = finished_or_all(td3), sum(not r["done"] for r in td3)
    steps = min((r["final_step"] for r in runs), default=0)
    so_far = "" if any(r["done"] for r in runs) else f" so far (at {steps:,}+ steps)"
    seeds = f"{len(runs)} seed{'s' * (len(runs) != 1)}" + (
        f", {under_way} more under way" if under_way and so_far == "" else ""
    )

    def ms(key):
        v = np.array([r[key] for r in runs], dtype=float)
        return (f"{v.mean():.2f} +- {v.std(ddof=1):.2f}" if len(v) > 1 else f"{v[0]:.2f}") + so_far

    lines = [
        "| AntBulletEnv-v0, 5e5 steps | max avg reward | final avg reward |",
        "|---|---|---|",
        f"| the paper (one seed) | {PAPER['max']:.2f} | {PAPER['final']:.2f} |",
    ]
    if runs:
        lines.append(f"| td3_ant.py, {seeds}: mean of per-seed maxima | {ms('max')} | {ms('final')} |")
    if len(runs) > 1 and not so_far:
        mean, std, step = mean_curve_max(runs)
        lines.append(
            f"| td3_ant.py, {seeds}: maximum of the mean curve (the TD3 paper's convention) | "
            f"{mean:.2f} +- {std:.2f} at step {step:,} | |"
        )
    return "\n".join(lines) + "\n"


def verified_markdown(path: str) -> str:
    """README.md's line on where `verify.py` found committed runs identical: results/verified.csv's rows, per
    CPU model (its family and model number), each run with the step it was checked through."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    found: dict[tuple[bool, str], list[str]] = {}
    for r in rows:
        held = r["result"].startswith("identical")
        where = r["run"].rstrip("/").removeprefix("results/").removeprefix("runs/")  # runs_portable_v1/...
        run = where + (f" to step {int(r['until']):,}" if held else "")
        cpu = machine_of_prose({"cpu": r["cpu"]})["cpu"]  # verified.csv names the CPU as verify.py said it
        found.setdefault((held, cpu_label(cpu, short=True)), []).append(run)
    said = lambda held: "; ".join(
        f"{cpu}: {', '.join(runs)}" for (h, cpu), runs in found.items() if h == held
    )
    text = f"`verify.py` found runs identical on {said(True) or 'no CPU yet'}"
    return text + (f"; and a difference on {said(False)}" if said(False) else "") + ".\n"


def draw_group(ax, runs: list[dict], color: str, name: str) -> None:
    """Mean over the runs and a +-std band (none for one seed), on their common steps."""
    n = min(len(r["rewards"]) for r in runs)
    steps = runs[0]["steps"][:n]
    stack = np.stack([r["rewards"][:n] for r in runs])
    mean, std = stack.mean(0), stack.std(0, ddof=1) if len(runs) > 1 else np.zeros(n)
    who = f"mean of {len(runs)} seeds" if len(runs) > 1 else f"seed {runs[0]['seed']}"
    ax.plot(steps, mean, color=color, linewidth=1.2, label=f"{name}: {who}")
    ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)


def short_title(group: str) -> str:
    return GROUP_TITLES.get(group, group).split(" (`")[0]


def finish_axes(ax, legend_size: int) -> None:
    ax.axhline(
        PAPER["max"], color="gray", linestyle="--", linewidth=1, label=f"the paper's max, {PAPER['max']}"
    )
    ax.legend(loc="upper left", fontsize=legend_size)
    ax.grid(alpha=0.3)


def new_figure(**kw):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["svg.hashsalt"] = "td3_ant"
    return plt, *plt.subplots(dpi=100, **kw)


def save(plt, fig, path: str) -> None:
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def plot_td3(groups: dict[str, list[dict]], path: str) -> None:
    """The paper's experiment over seeds, seed 0 (the paper's seed) on its own."""
    plt, fig, ax = new_figure(figsize=(8, 4.8))
    runs = finished_or_all(groups.get("td3", []))
    if runs:
        draw_group(ax, runs, "C0", short_title("td3"))
        zero = [r for r in runs if r["seed"] == 0]
        if zero:
            ax.plot(zero[0]["steps"], zero[0]["rewards"], color="k", linewidth=0.8, label="seed 0")
    finish_axes(ax, 8)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("average evaluation reward (10 episodes)")
    ax.set_title("TD3 on AntBulletEnv-v0")
    save(plt, fig, path)


def plot_ablations(groups: dict[str, list[dict]], path: str) -> None:
    """One panel per ablation, each beside TD3, on shared axes: six curves in one panel cannot be read."""
    names = [g for g in GROUP_TITLES if g != "td3" and g in groups]
    names += sorted(g for g in groups if g not in GROUP_TITLES)
    cols = 3 if len(names) > 2 else max(len(names), 1)
    rows = max(1, -(-len(names) // cols))
    plt, fig, axes = new_figure(
        nrows=rows, ncols=cols, figsize=(4.4 * cols, 3.4 * rows), sharex=True, sharey=True, squeeze=False
    )
    td3 = finished_or_all(groups.get("td3", []))
    for i, ax in enumerate(axes.flat):
        if i >= len(names):
            ax.axis("off")
            continue
        if td3:
            draw_group(ax, td3, "C0", "TD3")
        draw_group(ax, finished_or_all(groups[names[i]]), "C3", short_title(names[i]))
        finish_axes(ax, 7)
        ax.set_title(short_title(names[i]), fontsize=10)
        if i % cols == 0:
            ax.set_ylabel("average evaluation reward")
        if i + cols >= len(names):  # the lowest panel of its column: label it (sharex hid its ticks)
            ax.set_xlabel("environment steps")
            ax.xaxis.set_tick_params(labelbottom=True)
    fig.suptitle("TD3 on AntBulletEnv-v0 and each ablation (mean and +-std band over seeds)")
    save(plt, fig, path)


def suite_runs(found: list[dict]) -> dict[str, list[dict]]:
    """The suite's TD3 runs (folders <env>_td3_seed<k>) by environment, in SUITE_ORDER, seeds in order."""
    by_env: dict[str, list[dict]] = {}
    for r in sorted(found, key=lambda r: r["seed"]):
        if r["suite"] and r["group"] == "td3":
            by_env.setdefault(r["env"], []).append(r)
    return {env: by_env[env] for env in ordered(by_env, SUITE_ORDER)}


def at_budget(run: dict, budget: int) -> dict | None:
    """The run's evaluations up to step `budget` (its CSV cut there); None if it has not reached it."""
    if run["final_step"] < budget:
        return None
    keep = run["steps"] <= budget
    steps, rewards = run["steps"][keep], run["rewards"][keep]
    best = int(np.argmax(rewards))
    return {
        "final": float(rewards[-1]),
        "max": float(rewards[best]),
        "max_step": int(steps[best]),
        "last_mean": float(rewards[-LAST:].mean()),
    }


def reached(runs: list[dict], budget: int) -> list[tuple[dict, dict]]:
    """(run, its statistics at `budget`) of each run that has reached the budget."""
    return [(r, s) for r, s in ((r, at_budget(r, budget)) for r in runs) if s is not None]


def n_seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n > 1 else "")


def mean_std(values: list[float]) -> str:
    """Mean +- sample std; one value alone; none: "-"."""
    if not values:
        return "-"
    v = np.array(values, dtype=float)
    return f"{v.mean():.2f} +- {v.std(ddof=1):.2f}" if len(v) > 1 else f"{v[0]:.2f}"


def fmt_ref(ref: tuple | None) -> str:
    return "-" if ref is None else f"{ref[0]} +- {ref[1]}" if ref[1] is not None else f"{ref[0]}"


def fmt_seeds(n: int) -> str:
    return "no seed yet" if n == 0 else "1 seed" if n == 1 else f"mean of {n} seeds"


def run_state(r: dict) -> str:
    return (
        f"{r['final_step']:,}" if r["done"] else f"{r['final_step']:,} of {r['target']:,} steps, unfinished"
    )


def fmt_machines(r: dict) -> str:
    """The CPU the run ran on; if it ran on several, each with the step it ran from."""
    cpus = []
    for m in r["machines"]:
        label = cpu_label(m["cpu"], short=True) if "cpu" in m else "not recorded"
        if not cpus or cpus[-1][1] != label:  # a stretch on the same CPU (another torch, script): one
            cpus.append((m["from_step"], label))
    if len(cpus) <= 1:
        return cpus[0][1] if cpus else "not recorded"
    return ", ".join(f"{cpu} from step {step:,}" for step, cpu in cpus)


def budget_cells(stats: dict | None) -> list[str]:
    """final | max (step) | last 10 of one run at one budget."""
    if stats is None:
        return ["-"] * 3
    return [
        f"{stats['final']:.2f}",
        f"{stats['max']:.2f} ({stats['max_step']:,})",
        f"{stats['last_mean']:.2f}",
    ]


def suite_seeds(by_env: dict[str, list[dict]]) -> list[int]:
    """The seeds any environment of the suite has run: one without a folder is one not started yet."""
    return sorted({r["seed"] for runs in by_env.values() for r in runs})


def not_started(runs: list[dict], seeds: list[int]) -> list[int]:
    return sorted(set(seeds) - {r["seed"] for r in runs})


def env_table(env: str, runs: list[dict], seeds: list[int] = ()) -> list[str]:
    """One row per seed (one of `seeds` without a run: not started), their mean +- std at each budget (over
    the seeds that reached it), the reference."""
    columns = [f"{label}: {c}" for label in BUDGETS.values() for c in ("final", "max (step)", f"last {LAST}")]
    out = [
        "| run | steps | CPU | wall time | " + " | ".join(columns) + " |",
        "|---" * (4 + len(columns)) + "|",
    ]
    for r in runs:
        cells = [c for b in BUDGETS for c in budget_cells(at_budget(r, b))]
        out.append(
            f"| seed {r['seed']} | {run_state(r)} | {fmt_machines(r)} | {hms(r['wall'])} | "
            + " | ".join(cells)
            + " |"
        )
    out += [
        f"| seed {k} | not started | - | - | " + " | ".join(["-"] * len(columns)) + " |"
        for k in not_started(runs, seeds)
    ]
    counts, cells = [], []
    for b, label in BUDGETS.items():
        stats = [s for _, s in reached(runs, b)]
        counts.append(f"{label}: {fmt_seeds(len(stats))}")
        cells += [mean_std([s[k] for s in stats]) for k in ("final", "max", "last_mean")]
    out.append(f"| mean +- std | {'; '.join(counts)} | - | - | " + " | ".join(cells) + " |")
    refs = REFERENCES.get(env, {})
    fujimoto, last10 = refs.get("fujimoto"), refs.get("fujimoto_last10", {})
    if fujimoto:
        cells = [c for b in BUDGETS for c in (fmt_ref(fujimoto.get(b)), "-", fmt_ref(last10.get(b)))]
        out.append(
            f"| reference, not ours: {REFERENCE_TITLES['fujimoto']} | - | - | - | " + " | ".join(cells) + " |"
        )
    return out


def welch(values: list[float], ref: tuple, n_ref: int = REFERENCE_SEEDS) -> tuple[float, float] | None:
    """Welch's t of our mean minus a reference's (mean, std over `n_ref` seeds), and its degrees of freedom
    (Welch-Satterthwaite); None for one seed of ours: no spread to estimate."""
    if len(values) < 2:
        return None
    ours, theirs = np.var(values, ddof=1) / len(values), ref[1] ** 2 / n_ref
    t = (np.mean(values) - ref[0]) / np.sqrt(ours + theirs)
    df = (ours + theirs) ** 2 / (ours**2 / (len(values) - 1) + theirs**2 / (n_ref - 1))
    return float(t), float(df)


def gap_to(values: list[float], ref: tuple) -> str:
    """How far our mean of `values` lies from a reference's (mean, std): above or below, and Welch's t."""
    ours, mean = float(np.mean(values)), ref[0]
    t = welch(values, ref)
    test = f"Welch's t {t[0]:.2f}, {t[1]:.1f} df" if t else "one seed: no t"
    return (
        f"{abs(ours - mean):.2f} {'above' if ours >= mean else 'below'} the reference's mean {mean} ({test})"
    )


def against_reference(env: str, runs: list[dict]) -> list[str]:
    """Per budget: our mean final (and mean last 10) beside the same-hyperparameter reference's mean, with
    Welch's t from both spreads, and which of our seeds end below that mean, so that an env below it says so
    under its table."""
    refs = REFERENCES.get(env, {})
    finals, lasts, parts = refs.get("fujimoto", {}), refs.get("fujimoto_last10", {}), []
    for b, label in BUDGETS.items():
        these = reached(runs, b)
        if b not in finals or not these:
            continue
        ours = [s["final"] for _, s in these]
        below = ", ".join(f"seed {r['seed']}" for r, s in these if s["final"] < finals[b][0]) or "none"
        text = f"- At {label} ({n_seeds(len(these))}): our final {np.mean(ours):.2f} is {gap_to(ours, finals[b])}"
        if b in lasts:
            last = [s["last_mean"] for _, s in these]
            text += f"; our last {LAST} {np.mean(last):.2f} is {gap_to(last, lasts[b])}"
        parts.append(f"{text}; our seeds with a final below {finals[b][0]}: {below}.")
    return ["", "**Against the reference.**", "", *parts] if parts else []


def quarter_mean(steps: np.ndarray, values: np.ndarray, start: int, reached: int) -> str:
    """The mean of the values at steps (start, start + QUARTER]; "-" before the run has reached its end."""
    keep = (steps > start) & (steps <= start + QUARTER)
    return "-" if reached < start + QUARTER or not keep.any() else f"{values[keep].mean():.2f}"


def quarter_table(runs: list[dict]) -> list[str]:
    """Per seed, how its run went: the mean evaluation of each quarter of the largest budget, the lowest
    evaluation in its second half, and the training statistics of its last quarter."""
    top = max(BUDGETS)
    starts = range(0, top, QUARTER)
    last, half = starts[-1], top // 2
    heads = [f"steps {a:,} to {a + QUARTER:,}" for a in starts]
    heads += [f"lowest after step {half:,} (step)", "critic loss, last quarter", "mean Q1, last quarter"]
    out = ["| run | " + " | ".join(heads) + " |", "|---" * (1 + len(heads)) + "|"]
    for r in runs:
        cells = [quarter_mean(r["steps"], r["rewards"], a, r["final_step"]) for a in starts]
        late = r["steps"] > half
        low = int(np.argmin(np.where(late, r["rewards"], np.inf)))
        cells.append(f"{r['rewards'][low]:.2f} ({r['steps'][low]:,})" if r["final_step"] >= top else "-")
        t = r["train"]
        cells += [quarter_mean(t["steps"], t[k], last, r["final_step"]) for k in ("critic_loss", "q_mean")]
        out.append(f"| seed {r['seed']} | " + " | ".join(cells) + " |")
    return ["", "**Quarter by quarter.**", "", *out]


def suite_markdown(by_env: dict[str, list[dict]]) -> str:
    """docs/results.md's suite tables: per environment, each seed and the mean at 5e5 and at 1e6 steps."""
    (low, low_label), (high, high_label) = list(BUDGETS.items())[:2]
    seeds = suite_seeds(by_env)
    lines = [
        "How each table is made:",
        "",
        f'- "{low_label}:" and "{high_label}:" columns: each run\'s evaluations up to step {low:,} (its CSV cut'
        f" there) and up to step {high:,}. final: the last evaluation; max: the best one (at its step); last"
        f" {LAST}: the mean of the last {LAST} evaluations.",
        "- mean +- std: over the seeds that reached that budget (sample std; one seed: its value).",
        '- steps: an unfinished run shows its steps so far and "-" at a budget it has not reached; "not'
        ' started": a seed that another environment has run and this one has not begun.',
        "- CPU: the model the run ran on and the instructions torch used, from its run record's machines; a"
        " run continued on another CPU lists each with the step it ran from (float results can differ across"
        ' CPUs, so no single machine reproduces such a run bit for bit); "not recorded": a run whose record'
        " does not name its CPU.",
        "- wall time: the CSV's last wall_seconds, the run's own time summed over its stretches (h:mm:ss;"
        " what else ran on the machine beside it is not recorded).",
        "- reference, not ours: the TD3 author's code run on pybullet by the georgesung/TD3 fork"
        f" ({REFERENCE_SEEDS} seeds,"
        f" mean +- sample std of the final evaluation and of the last {LAST}, from its curves; how its protocol"
        " differs from ours is said below the tables).",
        "- Against the reference: at each budget some seed has reached, the mean final and the mean last"
        f" {LAST} of our seeds that reached it (the mean row), how far above or below the reference's mean of"
        f" the same statistic each is, with Welch's t (that gap over sqrt(s^2/n + S^2/{REFERENCE_SEEDS}), from"
        f" the sample std s of our n seeds and S of the reference's {REFERENCE_SEEDS}) and its"
        " Welch-Satterthwaite degrees of freedom"
        " (two-sided at 5%, |t| must exceed 2.26 at 9 df and 4.30 at 2), and which of our seeds end that"
        " budget below the reference's mean final.",
        f"- Quarter by quarter: each seed's mean evaluation over each quarter of {high:,} steps (\"steps 0 to"
        f' {QUARTER:,}": the evaluations of steps 5,000 to {QUARTER:,}, {QUARTER // 5000} for a run evaluated'
        ' every 5,000 steps; "-" until the run has reached the quarter\'s end), its lowest evaluation after'
        f" step {low:,} (once it has finished), and the train CSV's critic loss and mean Q1(s, a) averaged over"
        " the evaluation intervals of its last quarter.",
    ]
    for env, runs in by_env.items():
        lines += ["", f"### {env}", "", *env_table(env, runs, seeds), *against_reference(env, runs)]
        lines += quarter_table(runs)
    return "\n".join(lines) + "\n"


def ours_at(runs: list[dict], budget: int, seeds: list[int] = ()) -> str:
    """The README's cell: the final evaluation at `budget`, mean +- std over the seeds that reached it."""
    finals = [s["final"] for _, s in reached(runs, budget)]
    running = sum(not r["done"] for r in runs)
    waiting = len(not_started(runs, seeds))
    if not finals:
        steps = max((r["final_step"] for r in runs), default=None)
        if steps is None:
            return "not run yet"
        more = f"; {waiting} not started" if waiting else ""
        return f"unfinished ({steps:,} steps{more})" if running else f"finished at {steps:,} steps{more}"
    return (
        f"{mean_std(finals)} ({n_seeds(len(finals))}"
        + (f", {running} unfinished" if running else "")
        + (f", {waiting} not started" if waiting else "")
        + ")"
    )


def readme_markdown(by_env: dict[str, list[dict]]) -> str:
    """README.md's suite summary: ours at 1e6 (final, mean +- std over the seeds) beside the TD3 author's
    code on pybullet with the same hyperparameters; the wide tables are docs/results.md's."""
    top, seeds = max(BUDGETS), suite_seeds(by_env)
    lines = [
        f"| env | td3_ant.py, final at {BUDGETS[top]} | {REFERENCE_TITLES['fujimoto']}: final |",
        "|---|---|---|",
    ]
    for env in ordered(set(by_env) | set(REFERENCES), SUITE_ORDER):
        refs = REFERENCES.get(env, {})
        lines.append(
            f"| {env} | {ours_at(by_env.get(env, []), top, seeds)} | {fmt_ref(refs.get('fujimoto', {}).get(top))} |"
        )
    lines += [
        "",
        f"Mean +- sample std of the seeds' final evaluations at step {top:,}; the last {LAST}, 5e5, each seed"
        " and other published results: [docs/results.md](docs/results.md#the-bullet-locomotion-suite-at-1e6-steps).",
    ]
    return "\n".join(lines) + "\n"


def draw_env(ax, env: str, runs: list[dict]) -> None:
    """One environment's panel: each seed faint, the mean and +-std band of the finished ones (as in the
    tables; a run still going would cut the mean at its last step), the reference's final value."""
    faint = {"color": "C0", "linewidth": 0.6, "alpha": 0.3}
    for i, r in enumerate(runs):  # one legend entry for them all ("_" is left out of it)
        ax.plot(r["steps"], r["rewards"], **faint, label="each seed" if i == 0 else "_")
    draw_group(ax, finished_or_all(runs), "C0", "TD3")
    top = max(BUDGETS)
    ref = REFERENCES.get(env, {}).get("fujimoto", {}).get(top)
    if ref:
        label = f"TD3 author's code (georgesung/TD3): {ref[0]} at {BUDGETS[top]}"
        ax.axhline(ref[0], color="gray", linestyle="--", linewidth=1, label=label)
    ax.set_xlim(0, max(r["target"] for r in runs))
    going = sum(not r["done"] for r in runs)
    ax.set_title(f"{env} ({n_seeds(len(runs))}" + (f", {going} unfinished)" if going else ")"), fontsize=10)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("average evaluation reward")
    ax.legend(loc="lower right", fontsize=7)  # the curves rise: that corner stays empty
    ax.grid(alpha=0.3)


def plot_suite(by_env: dict[str, list[dict]], path: str) -> None:
    """One panel per environment, two per row: their rewards differ in scale, so no shared y axis."""
    cols = min(len(by_env), 2)
    rows = -(-len(by_env) // cols)
    plt, fig, axes = new_figure(nrows=rows, ncols=cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i < len(by_env):
            env = list(by_env)[i]
            draw_env(ax, env, by_env[env])
        else:
            ax.axis("off")
    fig.suptitle(
        "TD3 (td3_ant.py) on the Bullet locomotion suite: each seed, mean and +-std band over the finished ones"
    )
    save(plt, fig, path)


def plot_suite_training(by_env: dict[str, list[dict]], path: str) -> None:
    """Where the seeds of an environment differ: a row per environment, each seed in its own color, its
    evaluations, critic loss and mean Q1(s, a) over steps (the train CSV's means per evaluation interval)."""
    columns = (
        ("average evaluation reward", None),
        ("critic loss", "critic_loss"),
        ("mean Q1(s, a)", "q_mean"),
    )
    rows = len(by_env)
    plt, fig, axes = new_figure(nrows=rows, ncols=3, figsize=(13, 2.8 * rows), squeeze=False)
    for axes_row, (env, runs) in zip(axes, by_env.items()):
        for ax, (label, key) in zip(axes_row, columns):
            for r in runs:
                xs, ys = (r["steps"], r["rewards"]) if key is None else (r["train"]["steps"], r["train"][key])
                ax.plot(xs, ys, color=f"C{r['seed'] % 10}", linewidth=0.9, label=f"seed {r['seed']}")
            if key == "critic_loss" and any(len(r["train"]["steps"]) for r in runs):
                ax.set_yscale("log")  # it spans decades as Q grows
            ax.set_xlim(0, max(r["target"] for r in runs))
            ax.set_title(f"{env}: {label}", fontsize=9)
            ax.grid(alpha=0.3)
        axes_row[0].legend(loc="lower right", fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("environment steps")
    fig.suptitle("TD3 on the Bullet suite, seed by seed: evaluations and training statistics")
    save(plt, fig, path)


def replace_between_markers(path: str, text: str, start: str = MARK_START, end: str = MARK_END) -> None:
    with open(path) as f:
        doc = f.read()
    if start not in doc or end not in doc:
        return
    head, rest = doc.split(start, 1)
    _, tail = rest.split(end, 1)
    with open(path, "w") as f:
        f.write(head + start + "\n" + text + end + tail)


def plot_run(folder: str) -> int:
    """One run, finished or still going: its evaluation curve, critic loss and mean Q over steps, into
    <folder>/results/<run>.png."""
    csvs = [path] if (path := run_csv(folder)) else []
    if not csvs:
        sys.stderr.write(f"plot_results.py: error: no run CSV under {folder}/results\n")
        return 2
    evaluations, rows = read_csvs(csvs[0][:-4])
    evals, train = [(r["timesteps"], r["avg_reward"]) for r in evaluations], train_stats(rows)
    plt, fig, axes = new_figure(nrows=3, figsize=(8, 7.5), sharex=True)
    for ax, (label, xs, ys) in zip(axes, (
        ("average evaluation reward", *zip(*evals)),
        ("critic loss (mean per interval)", train["steps"], train["critic_loss"]),
        ("mean Q1(s, a)", train["steps"], train["q_mean"]),
    )):  # fmt: skip
        ax.plot(xs, ys, color="C0", linewidth=1.2)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("environment steps")
    name = os.path.basename(csvs[0])[:-4]
    axes[0].set_title(f"{name} ({os.path.basename(os.path.abspath(folder))})")
    save(plt, fig, csvs[0][:-4] + ".png")
    print(f"wrote {csvs[0][:-4]}.png")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run", default="", help="plot this one run folder (evaluations, critic loss, Q) instead"
    )
    parser.add_argument("--runs", default="results/runs", help="folder of run folders")
    parser.add_argument("--out", default="results", help="where summary.md and the PNGs go")
    parser.add_argument(
        "--readme",
        default="none",
        help="a file whose summary and suite sections are rewritten (docs/results.md)",
    )
    parser.add_argument(
        "--readme_main",
        default="none",
        help="a file whose ant, suite and verified blocks are rewritten (README.md)",
    )
    args = parser.parse_args(argv)
    if args.run:
        return plot_run(args.run)
    for named in (f for f in (args.readme, args.readme_main) if f != "none" and not os.path.isfile(f)):
        sys.stderr.write(f"plot_results.py: error: {named} is not a file (--readme, --readme_main)\n")
        return 2
    found = [r for r in (read_run(d) for d in sorted(glob.glob(os.path.join(args.runs, "*")))) if r]
    if not found:
        sys.stderr.write(f"plot_results.py: error: no run CSVs under {args.runs}\n")
        return 2
    os.makedirs(args.out, exist_ok=True)
    runs = [r for r in found if not r["suite"]]  # the Ant experiment and its ablations
    if runs:
        write_ant(runs, args)
    by_env = suite_runs(found)
    if by_env:
        write_suite(by_env, args)
    return 0


def write_ant(runs: list[dict], args) -> None:
    """summary.md, ant_td3.png, ablations.png and the summary section of --readme."""
    groups: dict[str, list[dict]] = {}
    for r in sorted(runs, key=lambda r: (r["group"], r["seed"])):
        groups.setdefault(r["group"], []).append(r)
    text = summary_markdown(groups)
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write("# Results\n\n" + text)
    plot_td3(groups, os.path.join(args.out, "ant_td3.png"))
    plot_ablations(groups, os.path.join(args.out, "ablations.png"))
    if args.readme != "none":  # only the files the caller names are rewritten
        replace_between_markers(args.readme, text)
    if args.readme_main != "none":
        replace_between_markers(args.readme_main, ant_readme_markdown(groups), ANT_START, ANT_END)
        verified = os.path.join(os.path.dirname(os.path.abspath(args.runs)), "verified.csv")
        if os.path.exists(verified):
            replace_between_markers(
                args.readme_main, verified_markdown(verified), VERIFIED_START, VERIFIED_END
            )
    print(text, end="")


def write_suite(by_env: dict[str, list[dict]], args) -> None:
    """suite.png, suite_training.png, the suite section of --readme and the suite-readme section of
    --readme_main."""
    text = suite_markdown(by_env)
    plot_suite(by_env, os.path.join(args.out, "suite.png"))
    plot_suite_training(by_env, os.path.join(args.out, "suite_training.png"))
    if args.readme != "none":
        replace_between_markers(args.readme, text, SUITE_START, SUITE_END)
    if args.readme_main != "none":
        replace_between_markers(args.readme_main, readme_markdown(by_env), README_START, README_END)
    print("\n" + text, end="")


if __name__ == "__main__":
    sys.exit(main())
