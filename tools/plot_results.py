#!/usr/bin/env python3
"""Tables and figures of the committed runs, from their run records and CSVs alone, the same bytes each time.

    python tools/plot_results.py --run DIR   # one run's evaluations, critic loss and Q: DIR/results/<run>.png
    python tools/plot_results.py             # reads results/runs/*, writes results/summary.md and the PNGs
    python tools/plot_results.py --readme docs/results.md --readme_main README.md   # and fills their tables

A folder <group>_seed<k> is a run of the Ant experiment (group td3: the paper's; the others: ablations), a
folder <env>_<variant>_seed<k> one of the Bullet suite (`tools/sweep.py --envs`). Each mean over seeds comes
with its 95% bootstrap interval over seeds, each reference with where it lies against that interval, each
difference of two groups' means with where 0 does; docs/results.md says how, and what each table means.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from typing import NamedTuple

import numpy as np
from scipy import stats

from records import figure, fill_block, fmt_machines, load_run, n_seeds, ordered, table, verified_markdown
from sweep import VARIANTS

PAPER = {"max": 2364.48, "max_step": 450323, "final": 2271.71, "after_random": 139.58}
GROUP_TITLES = {name: title for name, (_, title) in VARIANTS.items()}  # sweep.py's variant table
SHORT_TITLES = {name: title.split(" (`")[0] for name, title in GROUP_TITLES.items()}  # the figures'
LAST = 10  # evaluations averaged for the "last 10" column: one evaluation alone is noisy (see buffer20k)
STATISTICS = {"max": "max", "final": "final", "last_mean": f"last {LAST}"}  # a run's, as the tables name them
# LAST, BUDGETS, BOOTSTRAP and SEED are also said in words: docs/results.md, README.md below the suite's block
# The marked blocks this fills: name -> (start, end); --readme has the first two, --readme_main the rest
BLOCKS = {
    name: (f"<!-- {name}:start -->", f"<!-- {name}:end -->")
    for name in ("summary", "suite", "ant-readme", "verified", "suite-readme")
}
SUITE_ORDER = ("HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "AntBulletEnv-v0")
BUDGETS = {500_000: "5e5", 1_000_000: "1e6"}  # the suite's tables at each: the run's CSV cut there
TOP = max(BUDGETS)  # the suite's whole runs, where every reference has a value
QUARTER = 250_000  # the quarter tables' width: the evaluations at steps in (k * QUARTER, (k + 1) * QUARTER]
# Published (mean, spread) per (entry, budget) on each task, in SUITE_ORDER's order. fujimoto and
# fujimoto_last10: the TD3 author's code (sfujim/TD3) with its defaults run on pybullet by georgesung/TD3 (10
# seeds; tools/benchmarks/references.py): the final evaluation and the mean of the last 10, +- the sample std
# over seeds. sb3: stable-baselines3's docs (modules/td3.rst, "Results", its tuned TD3): the final evaluation
# over 3 seeds, +- the standard error. Other published results: docs/results.md.
PUBLISHED = {  # HalfCheetah, Hopper, Walker2D, Ant
    ("fujimoto", 500_000): ((1755, 592), (2121, 309), (1394, 459), (1975, 597)),
    ("fujimoto", 1_000_000): ((2165, 528), (2431, 249), (1392, 643), (2712, 222)),
    ("fujimoto_last10", 500_000): ((1733, 581), (2126, 307), (1419, 363), (1838, 640)),
    ("fujimoto_last10", 1_000_000): ((2143, 543), (2348, 244), (1556, 409), (2704, 237)),
    ("sb3", 1_000_000): ((2774, 35), (2429, 126), (2063, 185), (3305, 43)),
}


def published_by_env(published: dict) -> dict[str, dict[str, dict[int, tuple]]]:
    """PUBLISHED as env -> entry -> budget -> (mean, spread), as tools/benchmarks/references.py reads it."""
    found: dict[str, dict[str, dict[int, tuple]]] = {}
    for (entry, budget), values in published.items():
        for env, value in zip(SUITE_ORDER, values):
            found.setdefault(env, {}).setdefault(entry, {})[budget] = value
    return found


REFERENCES = published_by_env(PUBLISHED)
REFERENCE_COLUMNS = (  # the suite table's references: (source, the statistic of ours, its REFERENCES entry)
    ("georgesung/TD3 (10 seeds, +- std)", "final", "fujimoto"),
    ("georgesung/TD3 (10 seeds, +- std)", "last_mean", "fujimoto_last10"),
    ("stable-baselines3 (3 seeds, +- standard error)", "final", "sb3"),
)
# The suite's aggregates: our last 10 over this REFERENCES entry's mean at this budget, a plain ratio (rliable
# normalises to (score - random) / (reference - random); no random policy's score is subtracted here)
NORMALISED_BY = {
    ("fujimoto_last10", 500_000): f"georgesung/TD3's mean last {LAST} at 5e5",
    ("fujimoto_last10", TOP): f"georgesung/TD3's mean last {LAST} at 1e6",
    ("sb3", TOP): "stable-baselines3's mean final at 1e6 (SB3 gives only the final)",
}
RATIO = "not rliable's random-to-reference normalisation"  # said beside every aggregate
# scipy.stats.bootstrap's settings: percentile intervals, as rliable's (BCa degenerates with 2 or 3 seeds)
BOOTSTRAP = {"confidence_level": 0.95, "n_resamples": 10_000, "method": "percentile"}
SEED = 0  # every bootstrap's generator starts from it: the same intervals, so the same bytes, each time
VERIFIED = os.path.join("measurements", "verified.csv")  # verify.py --append_to's rows, beside --runs
SUMMARY_HEAD = (
    "# Results\n\nMade by `python tools/plot_results.py` from the CSVs under `results/runs/`; what the tables"
    " mean: [../docs/results.md](../docs/results.md#the-generated-tables).\n\n"
)


class Aggregate(NamedTuple):
    """One of the suite's aggregates: its NORMALISED_BY label and budget, its runs and tasks, the IQM."""

    label: str
    budget: int
    runs: int
    tasks: int
    ci: tuple


# ---------------------------------------------------------------------------- reading the runs
def summarize(steps: np.ndarray, rewards: np.ndarray) -> dict:
    """The maximum evaluation and its step, the final one, and the mean of the last LAST."""
    best = int(np.argmax(rewards))
    last = float(rewards[-LAST:].mean())
    return dict(max=float(rewards[best]), max_step=int(steps[best]), final=float(rewards[-1]), last_mean=last)


def at_budget(run: dict, budget: int) -> dict | None:
    """The run's statistics with its CSV cut at step `budget`; None if it has not reached it."""
    if run["final_step"] < budget:
        return None
    keep = run["steps"] <= budget
    return summarize(run["steps"][keep], run["rewards"][keep])


def read_run(folder: str) -> dict | None:
    """records.load_run's run, with its statistics and its first step at 2000 or more (None: never)."""
    run = load_run(folder)
    if run is None:
        return None
    reach = np.nonzero(run["rewards"] >= 2000)[0]
    run["reach2000"] = int(run["steps"][reach[0]]) if len(reach) else None
    return summarize(run["steps"], run["rewards"]) | run


def finished_or_all(runs: list[dict]) -> list[dict]:
    """Group statistics use the finished runs; a group with none finished uses what there is."""
    return [r for r in runs if r["done"]] or runs


def reached(runs: list[dict], budget: int) -> list[dict]:
    """The statistics at `budget` of each run that has reached it."""
    return [at_budget(r, budget) for r in runs if r["final_step"] >= budget]


# ---------------------------------------------------------------------------- intervals over seeds
def interval(samples: list, statistic=np.mean) -> tuple:
    """(statistic, low, high): its 95% bootstrap interval over each sample's last axis, the seeds. Each sample
    is resampled on its own: a sample per task is rliable's stratified bootstrap. One seed: low, high nan."""
    samples = [np.asarray(s, dtype=float) for s in samples]
    value = statistic(*samples, axis=-1)
    if min(s.shape[-1] for s in samples) < 2:
        return value, np.nan, np.nan
    rng = np.random.default_rng(SEED)  # afresh each time: no interval depends on those computed before it
    found = stats.bootstrap(samples, statistic, axis=-1, rng=rng, **BOOTSTRAP).confidence_interval
    return value, found.low, found.high


def over_seeds(runs: list[dict], key: str) -> tuple | None:
    """The mean and interval of one statistic over runs (or their statistics at a budget); no runs: None."""
    return interval([[r[key] for r in runs]]) if runs else None


def mean_less(ours, theirs, axis: int = -1):
    """Our group's mean less theirs: the statistic of a difference's interval, the groups two samples, each
    resampled on its own (a seed k of one is no pair of the other's: the runs part once updates begin)."""
    return np.mean(ours, axis=axis) - np.mean(theirs, axis=axis)


def iqm(*samples, axis: int = -1):
    """rliable's interquartile mean: the mean of the middle half of the samples' scores pooled."""
    return stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def verdict(ci: tuple, reference: float) -> str:
    """Where a reference lies against our interval (0 against a difference's): inside, "within noise"; below
    it, ours is "above"; above it, "below"; one seed of ours (no interval): "n/a"."""
    _, low, high = ci
    if np.isnan(low):
        return "n/a"
    if reference < low:
        return "above"
    if reference > high:
        return "below"
    return "within noise"


# ---------------------------------------------------------------------------- markdown: one cell
def fmt_ci(ci: tuple | None, more: str = "", spec: str = ".2f") -> str:
    """ "2592.14 [2404.86, 2779.42]": a mean and its interval ("[n/a]": one seed; none: "-"), then `more`."""
    if ci is None:
        return "-"
    value, low, high = ci
    ends = "n/a" if np.isnan(low) else f"{low:{spec}}, {high:{spec}}"
    return f"{value:{spec}} [{ends}]{more}"


def fmt_ref(ref: tuple | None, ci: tuple | None = None) -> str:
    """A reference's mean +- spread, and given our interval, where ours lies against it."""
    if ref is None:
        return "-"
    text = f"{ref[0]} +- {ref[1]}"
    if ci:
        text += f" (ours: {verdict(ci, ref[0])})"
    return text


def run_values(s: dict | None) -> list[str]:
    """A run's max (step), final and last 10 (or its statistics at a budget; None, not reached: "-")."""
    if s is None:
        return ["-"] * len(STATISTICS)
    return [f"{s['max']:.2f} ({s['max_step']:,})", f"{s['final']:.2f}", f"{s['last_mean']:.2f}"]


# ---------------------------------------------------------------------------- the Ant experiment
def group_row(title: str, runs: list[dict], td3: list[dict]) -> list:
    """A group's seeds and statistics, where the paper's max and final lie against its intervals, and (a
    variant, given TD3's runs) its mean final and last 10 less TD3's, with where 0 lies against each."""
    running = sum(not r["done"] for r in runs)
    counted = finished_or_all(runs)
    seeds = f"{len(runs) - running}"
    if running:
        seeds += f" (+{running} unfinished, not counted)" if len(counted) < len(runs) else " (all unfinished)"
    so_far = " so far" if running and not any(r["done"] for r in counted) else ""
    reach = [r["reach2000"] for r in counted if r["reach2000"] is not None]
    when = f", step {reach[0]:,}" if len(reach) == 1 else ""
    if len(reach) > 1:
        when = f", mean step {np.mean(reach):,.0f}"
    cis = {k: over_seeds(counted, k) for k in STATISTICS}
    paper = "; ".join(verdict(cis[k], PAPER[k]) for k in ("max", "final"))
    against = "-"
    if td3:
        sides = []
        for k in ("final", "last_mean"):
            ci = interval([[r[k] for r in counted], [r[k] for r in td3]], mean_less)
            sides.append(f"{verdict(ci, 0.0)} ({fmt_ci(ci, spec='+.2f')})")
        against = "; ".join(sides)
    cells = [fmt_ci(ci, so_far) for ci in cis.values()]
    return [title, seeds, *cells, paper, against, f"{len(reach)}/{len(counted)} runs{when}"]


def ant_table(groups: dict[str, list[dict]], columns: int = 8) -> list[str]:
    """The Ant table's first `columns` columns: the paper's row, then each group's (TD3 first, with its mean
    curve's maximum by the TD3 paper's convention, then the variants in sweep.py's order)."""
    td3 = groups.get("td3", [])
    done = [r for r in td3 if r["done"]]
    paper = f"{PAPER['max']:.2f} (near step {PAPER['max_step']:,})"
    rows = [["the paper (one seed)", 1, paper, f"{PAPER['final']:.2f}", "-", "-", "-", "-"]]
    for g in ordered(groups, GROUP_TITLES):
        rows.append(group_row(GROUP_TITLES.get(g, g), groups[g], finished_or_all(td3) if g != "td3" else []))
        if g == "td3" and len(done) > 1:
            n = min(len(r["rewards"]) for r in done)
            stack = np.stack([r["rewards"][:n] for r in done])
            best = int(np.argmax(stack.mean(0)))
            ci = interval([stack[:, best]])
            std = stack[:, best].std(ddof=1)
            value = f"{fmt_ci(ci)} +- {std:.2f} (step {done[0]['steps'][best]:,})"
            title = "TD3's mean curve at its maximum (the TD3 paper's convention; +- the sample std there)"
            rows.append([title, len(done), value, "-", "-", verdict(ci, PAPER["max"]), "-", "-"])
    head = ["group", "seeds", *(f"{name} avg reward" for name in STATISTICS.values())]
    head += ["ours against the paper's max; final", f"ours less TD3, against 0: final; last {LAST}"]
    head += ["reached 2000"]
    return table(head[:columns], [row[:columns] for row in rows])


def summary_markdown(groups: dict[str, list[dict]]) -> str:
    runs = runs_table([r for g in ordered(groups, GROUP_TITLES) for r in groups[g]], {None: ""})
    lines = [*ant_table(groups), "", "Per run:", "", *runs, *bf16_against_fp32(groups)]
    first = [r for r in groups.get("td3", []) if len(r["rewards"]) > 2 and r["steps"][2] == 10000]
    if first:
        per_seed = ", ".join(f"seed {r['seed']}: {r['rewards'][2]:.2f}" for r in first)
        said = "After the 1e4 random steps (evaluation at step 10,000, before any update)"
        lines += ["", f"{said}: {per_seed}; the paper reports {PAPER['after_random']:.2f}."]
    return "\n".join(lines) + "\n"


def group_difference(ours: list[dict], theirs: list[dict], who: str) -> str:
    """`who`, then per statistic our group's mean less theirs [its interval], where 0 lies against it, and
    Welch's t (scipy's ttest_ind, unequal variances)."""
    cells = []
    for key, name in STATISTICS.items():
        a = [r[key] for r in ours]
        b = [r[key] for r in theirs]
        ci = interval([a, b], mean_less)
        welch = stats.ttest_ind(a, b, equal_var=False)
        t = f"Welch's t {welch.statistic:.2f}, {welch.df:.1f} df"
        cells.append(f"{name} {fmt_ci(ci, spec='+.2f')}, {verdict(ci, 0.0)} ({t})")
    said = "the difference of the group means [its 95% interval] against 0"
    return f"{who}, {said}: {'; '.join(cells)}."


def bf16_against_fp32(groups: dict[str, list[dict]]) -> list[str]:
    """bf16's means less fp32's (TD3's) over their finished seeds, with intervals and Welch's t."""
    fp32 = [r for r in groups.get("td3", []) if r["done"]]
    bf16 = [r for r in groups.get("bf16", []) if r["done"]]
    if len(fp32) < 2 or len(bf16) < 2:
        return []
    return ["", group_difference(bf16, fp32, f"bf16 ({len(bf16)} seeds) less fp32 ({len(fp32)} seeds)")]


def ant_readme_markdown(groups: dict[str, list[dict]]) -> str:
    """README.md's paper table: the Ant table's first six columns, its rows of the paper and of TD3."""
    return "\n".join(ant_table({g: runs for g, runs in groups.items() if g == "td3"}, 6)) + "\n"


# ---------------------------------------------------------------------------- the Bullet suite
def suite_runs(found: list[dict]) -> dict[str, list[dict]]:
    """The suite's TD3 runs (folders <env>_td3_seed<k>) by environment, in SUITE_ORDER, seeds in order."""
    td3 = sorted((r for r in found if r["suite"] and r["group"] == "td3"), key=lambda r: r["seed"])
    return {env: [r for r in td3 if r["env"] == env] for env in ordered({r["env"] for r in td3}, SUITE_ORDER)}


def runs_table(runs: list[dict], budgets: dict) -> list[str]:
    """A row per run: its steps, CPU and time, its statistics at each of `budgets` (step -> label; None: at
    its last evaluation) and its first step at 2000 or more."""
    rows = []
    for r in runs:
        state = f"{r['final_step']:,}" + ("" if r["done"] else f" of {r['target']:,} steps, unfinished")
        s = int(round(r["wall"]))  # h:mm:ss, hours past 24 too (here, not td3_ant.py's: no torch loaded)
        wall = f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
        values = [cell for b in budgets for cell in run_values(at_budget(r, b) if b else r)]
        reach = "-" if r["reach2000"] is None else f"{r['reach2000']:,}"
        rows.append([r["name"].removeprefix(r["env"] + "_"), state, fmt_machines(r), wall, *values, reach])
    columns = [label + c for label in budgets.values() for c in ("max (step)", "final", f"last {LAST}")]
    return table(["run", "steps", "CPU", "wall time", *columns, "first step >= 2000"], rows)


def suite_table(by_env: dict[str, list[dict]], budgets: list[int]) -> list[str]:
    """Per environment and budget, over our seeds that reached it: the final and the last 10, mean [95%
    interval]; beside each, every reference that gives that statistic, with where ours lies against it."""
    rows = []
    for env in ordered(set(by_env) | set(REFERENCES), SUITE_ORDER):
        runs = by_env.get(env, [])
        given = REFERENCES.get(env, {})
        running = sum(not r["done"] for r in runs)
        for b in budgets:
            cis = {k: over_seeds(reached(runs, b), k) for k in ("final", "last_mean")}
            count = n_seeds(len(reached(runs, b))) + (f", {running} unfinished" if running else "")
            row = [env, BUDGETS[b], fmt_ci(cis["final"]) + f" ({count})", fmt_ci(cis["last_mean"])]
            rows.append(row + [fmt_ref(given.get(e, {}).get(b), cis[k]) for _, k, e in REFERENCE_COLUMNS])
    head = [f"{name}: {STATISTICS[k]}" for name, k, _ in REFERENCE_COLUMNS]
    return table(["env", "steps", "td3_ant.py: final", f"last {LAST}", *head], rows)


def quarter_table(runs: list[dict]) -> list[str]:
    """Per seed, how its run went: the mean evaluation of each quarter of the largest budget, the lowest
    evaluation in its second half, and the training statistics of its last quarter ("-": not reached yet)."""
    starts = range(0, TOP, QUARTER)
    half = TOP // 2
    rows = []

    def quarter(steps, values, start, run):  # the mean of the values at steps (start, start + QUARTER]
        keep = (steps > start) & (steps <= start + QUARTER)
        return "-" if run["final_step"] < start + QUARTER or not keep.any() else f"{values[keep].mean():.2f}"

    for r in runs:
        low = int(np.argmin(np.where(r["steps"] > half, r["rewards"], np.inf)))
        lowest = f"{r['rewards'][low]:.2f} ({r['steps'][low]:,})" if r["final_step"] >= TOP else "-"
        evaluations = [quarter(r["steps"], r["rewards"], a, r) for a in starts]
        t = r["train"]
        training = [quarter(t["timesteps"], t[k], starts[-1], r) for k in ("critic_loss", "q_mean")]
        rows.append([f"seed {r['seed']}", *evaluations, lowest, *training])
    head = [f"steps {a:,} to {a + QUARTER:,}" for a in starts]
    head += [f"lowest after step {half:,} (step)", "critic loss, last quarter", "mean Q1, last quarter"]
    return ["", "**Quarter by quarter.**", "", *table(["run", *head], rows)]


def aggregate(by_env: dict[str, list[dict]]) -> list[Aggregate]:
    """rliable's aggregate per NORMALISED_BY entry: the IQM of every seed's last 10 over its task's reference
    mean (a plain ratio), all tasks pooled, its interval resampling seeds within tasks."""
    found = []
    for (entry, budget), label in NORMALISED_BY.items():
        scores = []
        for env, runs in by_env.items():
            ref = REFERENCES.get(env, {}).get(entry, {}).get(budget)
            got = reached(runs, budget)
            if ref and got:
                scores.append([s["last_mean"] / ref[0] for s in got])
        if scores:
            pooled = sum(map(len, scores))
            found.append(Aggregate(label, budget, pooled, len(scores), interval(scores, iqm)))
    return found


def aggregate_table(found: list[Aggregate]) -> list[str]:
    """The aggregates as a table: the reference each is over, its runs, the IQM, where 1 lies."""
    rows = []
    for a in found:
        rows.append([a.label, f"{a.runs} ({a.tasks} tasks)", fmt_ci(a.ci, spec=".3f"), verdict(a.ci, 1)])
    head = f"our last {LAST} over the reference's mean ({RATIO})"
    return table([head, "runs", "IQM [95% interval]", "ours against 1"], rows)


def suite_markdown(by_env: dict[str, list[dict]], found: list[Aggregate]) -> str:
    """docs/results.md's suite tables (said above them): each seed per task, ours against the references."""
    lines = []
    budgets = {b: f"{label}: " for b, label in BUDGETS.items()}
    for env, runs in by_env.items():
        lines += ["", f"### {env}", "", *runs_table(runs, budgets), *quarter_table(runs)]
    lines += ["", "### The four tasks against the references", "", *suite_table(by_env, list(BUDGETS))]
    if found:
        lines += ["", "### The four tasks together", "", *aggregate_table(found)]
    return "\n".join(lines[1:]) + "\n"


def readme_markdown(by_env: dict[str, list[dict]], found: list[Aggregate] = ()) -> str:
    """README.md's suite summary: the suite's table and its aggregates at 1e6."""
    lines = suite_table(by_env, [TOP])
    at_top = [a for a in found if a.budget == TOP]
    if at_top:
        lines += ["", *aggregate_table(at_top)]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- figures
def draw_means(ax, curves: list[tuple], line: tuple | None, legend: str = "upper left") -> None:
    """A panel: for each (runs, color, name) the runs' mean on their common steps, shaded with its 95%
    bootstrap interval over seeds at each step (one seed: no band); `line` (value, label) dashed; the grid."""
    for runs, color, name in curves:
        n = min(len(r["rewards"]) for r in runs)
        steps = runs[0]["steps"][:n]
        stack = np.stack([r["rewards"][:n] for r in runs], axis=-1)
        mean, low, high = interval([stack])
        who = f"mean of {len(runs)} seeds" if len(runs) > 1 else f"seed {runs[0]['seed']}"
        ax.plot(steps, mean, color=color, linewidth=1.2, label=f"{name}: {who}")
        if len(runs) > 1:
            ax.fill_between(steps, low, high, color=color, alpha=0.2, linewidth=0)
    if line:
        ax.axhline(line[0], color="gray", linestyle="--", linewidth=1, label=line[1])
    ax.legend(loc=legend, fontsize=7)
    ax.grid(alpha=0.3)


def plot_ant(groups: dict[str, list[dict]], path: str, names: list[str], panel: tuple) -> None:
    """A panel per name on shared axes: TD3's mean and, for a variant, the variant's beside it (six curves in
    one panel cannot be read); TD3's own panel adds seed 0, the paper's seed, alone."""
    cols = 3 if len(names) > 2 else max(len(names), 1)
    td3 = finished_or_all(groups.get("td3", []))

    def draw(i, ax):
        seed0 = [r for r in td3 if r["seed"] == 0]
        if names[i] == "td3" and seed0:
            ax.plot(seed0[0]["steps"], seed0[0]["rewards"], color="k", linewidth=0.8, label="seed 0")
        curves = [(td3, "C0", SHORT_TITLES["td3"])] if td3 else []
        if names[i] != "td3":
            curves.append((finished_or_all(groups[names[i]]), "C3", SHORT_TITLES.get(names[i], names[i])))
        draw_means(ax, curves, (PAPER["max"], f"the paper's max, {PAPER['max']}"))
        ax.set_title(SHORT_TITLES.get(names[i], names[i]), fontsize=10)
        if i % cols == 0:
            ax.set_ylabel("average evaluation reward (10 episodes)")
        if i + cols >= len(names):  # the lowest panel of its column: label it (sharex hid its ticks)
            ax.set_xlabel("environment steps")
            ax.xaxis.set_tick_params(labelbottom=True)

    title = "TD3 on AntBulletEnv-v0" + (" and each ablation" if names != ["td3"] else "")
    title += ": the means over seeds, shaded with their 95% bootstrap intervals"
    figure(path, len(names), cols, panel, draw, title, sharex=True, sharey=True)


def draw_env(ax, env: str, runs: list[dict]) -> None:
    """One environment's panel: each seed faint, the finished ones' mean and its 95% interval (as in the
    tables; a run still going would cut the mean at its last step), the reference's final value."""
    faint = {"color": "C0", "linewidth": 0.6, "alpha": 0.3}
    for i, r in enumerate(runs):  # one legend entry for them all ("_" is left out of it)
        ax.plot(r["steps"], r["rewards"], **faint, label="_" if i else "each seed")
    ref = REFERENCES.get(env, {}).get("fujimoto", {}).get(TOP)
    line = None
    if ref:
        line = (ref[0], f"TD3 author's code (georgesung/TD3): {ref[0]} at {BUDGETS[TOP]}")
    # the legend lower right: the curves rise, so that corner stays empty
    draw_means(ax, [(finished_or_all(runs), "C0", "TD3")], line, "lower right")
    going = sum(not r["done"] for r in runs)
    ax.set_xlim(0, max(r["target"] for r in runs))
    ax.set_title(f"{env} ({n_seeds(len(runs))}" + (f", {going} unfinished)" if going else ")"), fontsize=10)
    ax.set(xlabel="environment steps", ylabel="average evaluation reward")


def plot_aggregate(found: list[Aggregate], path: str) -> None:
    """The suite's aggregates: each IQM of our scores, its stratified bootstrap interval, beside 1."""

    def draw(_, ax):
        for y, a in enumerate(found):  # one seed in a task: no interval, no bar
            value, low, high = a.ci
            ax.errorbar(value, y, xerr=[[value - low], [high - value]], fmt="o", color="C0", capsize=4)
        ax.axvline(1.0, color="gray", linestyle="--", linewidth=1)
        ax.set_yticks(range(len(found)), [f"over {a.label}\n({a.runs} runs, {a.tasks} tasks)" for a in found])
        ax.set_ylim(len(found) - 0.5, -0.5)
        ax.set_xlabel(f"IQM of our last {LAST} over the reference's mean\n(a ratio, {RATIO})")
        ax.grid(alpha=0.3)

    title = "The Bullet suite: the IQM and its 95% stratified bootstrap interval (1: the reference's level)"
    figure(path, 1, 1, (10, 1.6 + 0.7 * len(found)), draw, title)


def plot_training(by_row: dict[str, list[dict]], path: str, title: str = "") -> None:
    """Where seeds differ: a row per name (an environment, or one run), each run's evaluations, critic loss
    and mean Q1(s, a) over steps (the train CSV's means per evaluation interval), each seed in one color."""
    columns = (
        ("average evaluation reward", None),
        ("critic loss", "critic_loss"),
        ("mean Q1(s, a)", "q_mean"),
    )
    names = list(by_row)
    width = len(columns)

    def draw(i, ax):
        name = names[i // width]
        label, key = columns[i % width]
        runs = by_row[name]
        for r in runs:
            xs = r["steps"] if key is None else r["train"]["timesteps"]
            ys = r["rewards"] if key is None else r["train"][key]
            ax.plot(xs, ys, color=f"C{r['seed'] % 10}", linewidth=0.9, label=f"seed {r['seed']}")
        if key == "critic_loss" and any(len(r["train"]["timesteps"]) for r in runs):
            ax.set_yscale("log")  # it spans decades as Q grows
        ax.set_xlim(0, max(r["target"] for r in runs))
        ax.set_title(f"{name}: {label}", fontsize=9)
        ax.grid(alpha=0.3)
        if key is None:
            ax.legend(loc="lower right", fontsize=7)
        if i >= width * (len(names) - 1):
            ax.set_xlabel("environment steps")

    figure(path, width * len(names), width, (13 / width, 2.8), draw, title)


# ---------------------------------------------------------------------------- the command
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for flag, default, what in (
        ("--run", "", "plot this one run folder (evaluations, critic loss, Q) instead"),
        ("--runs", "results/runs", "folder of run folders"),
        ("--out", "results", "where summary.md and the PNGs go"),
        ("--readme", "none", "a file whose summary and suite blocks are rewritten (docs/results.md)"),
        ("--readme_main", "none", "a file whose ant, suite and verified blocks are rewritten (README.md)"),
    ):
        parser.add_argument(flag, default=default, help=what)
    args = parser.parse_args(argv)
    if args.run:  # one run, finished or not, as a row of the training figure: <run>.png beside its CSV
        r = read_run(args.run)
        if not r:
            sys.stderr.write(
                f"plot_results.py: error: no run CSV with evaluations under {args.run}/results\n"
            )
            return 2
        plot_training({f"{r['name']} ({os.path.basename(r['prefix'])})": [r]}, r["prefix"] + ".png")
        print(f"wrote {r['prefix']}.png")
        return 0
    for named in (args.readme, args.readme_main):
        if named != "none" and not os.path.isfile(named):
            sys.stderr.write(f"plot_results.py: error: {named} is not a file (--readme, --readme_main)\n")
            return 2
    runs = [read_run(d) for d in sorted(glob.glob(os.path.join(args.runs, "*")))]
    found = [r for r in runs if r]
    if not found:
        sys.stderr.write(f"plot_results.py: error: no run CSVs under {args.runs}\n")
        return 2
    os.makedirs(args.out, exist_ok=True)
    texts = {}  # block -> its text
    groups = {}  # the Ant runs by group
    for r in sorted((r for r in found if not r["suite"]), key=lambda r: (r["group"], r["seed"])):
        groups.setdefault(r["group"], []).append(r)
    if groups:
        texts["summary"] = summary_markdown(groups)
        texts["ant-readme"] = ant_readme_markdown(groups)
        with open(os.path.join(args.out, "summary.md"), "w") as f:
            f.write(SUMMARY_HEAD + texts["summary"])
        plot_ant(groups, os.path.join(args.out, "ant_td3.png"), ["td3"], (8, 4.8))
        variants = ordered(set(groups) - {"td3"}, GROUP_TITLES)
        plot_ant(groups, os.path.join(args.out, "ablations.png"), variants, (4.4, 3.4))
        verified = os.path.join(os.path.dirname(os.path.abspath(args.runs)), VERIFIED)
        if os.path.exists(verified):
            texts["verified"] = verified_markdown(verified)
        print(texts["summary"], end="")
    suite = suite_runs(found)
    if suite:
        iqms = aggregate(suite)
        texts["suite"] = suite_markdown(suite, iqms)
        texts["suite-readme"] = readme_markdown(suite, iqms)
        envs = list(suite)

        def draw_suite(i, ax):
            draw_env(ax, envs[i], suite[envs[i]])

        title = "TD3 (td3_ant.py) on the Bullet suite: each seed; the finished ones' mean, its 95% interval"
        figure(
            os.path.join(args.out, "suite.png"), len(envs), min(len(envs), 2), (5.2, 3.8), draw_suite, title
        )
        if iqms:
            plot_aggregate(iqms, os.path.join(args.out, "suite_iqm.png"))
        title = "TD3 on the Bullet suite, seed by seed: evaluations and training statistics"
        plot_training(suite, os.path.join(args.out, "suite_training.png"), title)
        print("\n" + texts["suite"], end="")
    for block, text in texts.items():
        path = args.readme if block in ("summary", "suite") else args.readme_main
        if path != "none":
            fill_block(path, *BLOCKS[block], text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
