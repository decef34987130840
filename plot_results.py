#!/usr/bin/env python3
"""Summarize the committed runs: tables and plots made from their run records and CSVs alone.

    python plot_results.py --run DIR       # one run's evaluations, critic loss and Q: DIR/results/<run>.png
    python plot_results.py                 # reads results/runs/*, writes results/summary.md and the PNGs
    python plot_results.py --readme docs/results.md --readme_main README.md   # and fills their tables

A run is a folder results/runs/<group>_seed<k>/ written by `td3_ant.py --out`; its group is the folder
name without `_seed<k>` ("td3" is the paper's experiment, the others are ablations). A folder
<env>_<variant>_seed<k>/ (`sweep.py --envs`) is a run of the Bullet locomotion suite: its TD3 runs make
results/suite.png, results/suite_training.png (each seed's evaluations, critic loss and Q) and the suite
tables, at 5e5 and 1e6 steps, beside published results. What the tables mean is said in docs/results.md.
Re-running this on the same files reproduces the same outputs byte for byte.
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
BLOCKS = {  # the marked blocks this fills: name -> (start, end); --readme has the first two, --readme_main the rest
    name: (f"<!-- {name}:start -->", f"<!-- {name}:end -->")
    for name in ("summary", "suite", "ant-readme", "verified", "suite-readme")
}
SUITE_ORDER = ("HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "AntBulletEnv-v0")
BUDGETS = {500_000: "5e5", 1_000_000: "1e6"}  # the suite's tables at each: the run's CSV cut there
QUARTER = 250_000  # the quarter tables' width: the evaluations at steps in (k * QUARTER, (k + 1) * QUARTER]
# The TD3 author's code (sfujim/TD3) with its defaults, run on pybullet by the fork github.com/georgesung/TD3
# (learning_curves/*.npy, 10 seeds): mean +- sample std of the final evaluation (fujimoto) and of the last 10
# (fujimoto_last10), at 5e5 and 1e6 steps (benchmarks/references.py); other published results: docs/results.md.
REFERENCES = {
    "AntBulletEnv-v0": {"fujimoto": {500_000: (1975, 597), 1_000_000: (2712, 222)}, "fujimoto_last10": {500_000: (1838, 640), 1_000_000: (2704, 237)}},
    "HalfCheetahBulletEnv-v0": {"fujimoto": {500_000: (1755, 592), 1_000_000: (2165, 528)}, "fujimoto_last10": {500_000: (1733, 581), 1_000_000: (2143, 543)}},
    "HopperBulletEnv-v0": {"fujimoto": {500_000: (2121, 309), 1_000_000: (2431, 249)}, "fujimoto_last10": {500_000: (2126, 307), 1_000_000: (2348, 244)}},
    "Walker2DBulletEnv-v0": {"fujimoto": {500_000: (1394, 459), 1_000_000: (1392, 643)}, "fujimoto_last10": {500_000: (1419, 363), 1_000_000: (1556, 409)}},
}  # fmt: skip
REFERENCE_SEEDS = 10  # georgesung/TD3's seeds, of which REFERENCES' fujimoto entries are mean and std
FUJIMOTO = "TD3 author's code on pybullet (georgesung/TD3, 10 seeds)"


# ---------------------------------------------------------------------------- reading the runs
def run_csv(folder: str) -> str | None:
    """The evaluation CSV of the run in `folder` (results/<policy>_<env>_<seed>.csv), if it has one."""
    csvs = sorted(
        p for p in glob.glob(os.path.join(folder, "results", "*.csv")) if not p.endswith("_train.csv")
    )
    return csvs[0] if csvs else None


def train_stats(rows: list[dict]) -> dict:
    """A run's training statistics per evaluation interval with updates (its train CSV's rows)."""
    rows = [r for r in rows if r["critic_loss"] is not None]
    return {
        "steps": np.array([r["timesteps"] for r in rows]),
        **{k: np.array([r[k] for r in rows]) for k in ("critic_loss", "q_mean")},
    }


def read_run(folder: str) -> dict | None:
    """A run's evaluations and statistics, from its CSVs and its record (None without evaluations)."""
    if (path := run_csv(folder)) is None or not (evaluations := read_csvs(path[:-4]))[0]:
        return None
    (rows, train), record = evaluations, read_record(path[:-4]) or {}
    name, env = (
        os.path.basename(folder.rstrip("/")),
        os.path.basename(path)[:-4].split("_", 1)[1].rsplit("_", 1)[0],
    )
    m = re.fullmatch(r"(.+)_seed(\d+)", name)
    group = m.group(1) if m else name
    steps, rewards, walls = (
        np.array([r[k] for r in rows]) for k in ("timesteps", "avg_reward", "wall_seconds")
    )
    best, reach = int(np.argmax(rewards)), np.nonzero(rewards >= 2000)[0]
    target = int(record.get("config", {}).get("max_timesteps", steps[-1]))
    return {
        "name": name, "env": env, "suite": group.startswith(env + "_"),  # sweep.py --envs: <env>_<variant>_seed<k>
        "group": group.removeprefix(env + "_"), "seed": int(m.group(2)) if m else 0, "steps": steps,
        "rewards": rewards, "max": rewards[best], "max_step": int(steps[best]), "final": rewards[-1],
        "final_step": int(steps[-1]), "target": target, "last_mean": float(rewards[-LAST:].mean()),
        "reach2000": int(steps[reach[0]]) if len(reach) else None, "wall": walls[-1], "done": int(steps[-1]) >= target,
        "machines": record.get("machines", []),  # (from_step, cpu, ...) of each stretch; none: not recorded
        "train": train_stats(train),
    }  # fmt: skip


def ordered(names, known) -> list[str]:
    """`names` in the order of `known`, then the unknown ones sorted."""
    known = list(known)
    return sorted(names, key=lambda n: (known.index(n) if n in known else len(known), n))


def finished_or_all(runs: list[dict]) -> list[dict]:
    """Group statistics use the finished runs; a group with none finished uses what there is."""
    return [r for r in runs if r["done"]] or runs


# ---------------------------------------------------------------------------- markdown: one table, one cell
def table(head: list, rows: list[list]) -> list[str]:
    """The one table writer: a markdown table's header, its rule and a line per row (an empty cell: "| |")."""
    line = lambda cells: ("| " + " | ".join(map(str, cells)) + " |").replace("|  |", "| |")
    return [line(head), "|---" * len(head) + "|", *map(line, rows)]


def mean_std(values, more: str = "") -> str:
    """Mean +- sample std of the values (one value alone; none: "-"), followed by `more`."""
    if not len(values):
        return "-"
    v = np.array(values, dtype=float)
    return (f"{v.mean():.2f} +- {v.std(ddof=1):.2f}" if len(v) > 1 else f"{v[0]:.2f}") + more


def fmt_ref(ref: tuple | None) -> str:
    return "-" if ref is None else f"{ref[0]} +- {ref[1]}" if ref[1] is not None else f"{ref[0]}"


def n_seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n > 1 else "")


def fill(path: str, block: str, text: str) -> None:
    """The one way a file is written into: `text` replaces what its `block` markers hold (none: no change)."""
    (start, end), doc = BLOCKS[block], open(path).read()
    if start in doc and end in doc:
        head, rest = doc.split(start, 1)
        with open(path, "w") as f:
            f.write(head + start + "\n" + text + end + rest.split(end, 1)[1])


# ---------------------------------------------------------------------------- the Ant experiment
def group_row(title: str, runs: list[dict]) -> list:
    running = len(runs) - sum(r["done"] for r in runs)
    counted = finished_or_all(runs)
    seeds = f"{len(runs) - running}" + (
        f" (+{running} unfinished, not counted)" if running and len(counted) < len(runs) else " (all unfinished)" if running else ""
    )  # fmt: skip
    so_far = " so far" if running and not any(r["done"] for r in counted) else ""
    reached = [r["reach2000"] for r in counted if r["reach2000"] is not None]
    when = (
        f", step {reached[0]:,}"
        if len(reached) == 1
        else f", mean step {np.mean(reached):,.0f}"
        if reached
        else ""
    )
    cells = [mean_std([r[k] for r in counted], so_far) for k in ("max", "final", "last_mean")]
    return [title, seeds, *cells, f"{len(reached)}/{len(counted)} runs{when}"]


def summary_markdown(groups: dict[str, list[dict]]) -> str:
    order = ordered(groups, GROUP_TITLES)  # the paper's setting first, then the variants in sweep.py's order
    paper = [
        "the paper (one seed)",
        1,
        f"{PAPER['max']:.2f} (near step {PAPER['max_step']:,})",
        f"{PAPER['final']:.2f}",
        "-",
        "-",
    ]
    lines = [
        "Generated by `python plot_results.py` from the CSVs under `results/runs/`: mean +- std (sample std)",
        f'over the finished seeds of each group (one seed: its value). "last {LAST} evaluations" is the mean of a run\'s',
        f"last {LAST} evaluation averages, less noisy than the final one alone. An unfinished run is",
        'marked with the steps it has so far; a group with no finished run shows its unfinished runs\' values "so far".',
        "",
        *table(["group", "seeds", "max avg reward", "final avg reward", f"last {LAST} evaluations", "reached 2000"],
               [paper] + [group_row(GROUP_TITLES.get(g, g), groups[g]) for g in order]),
        "", "Per run:", "",
        *table(["run", "steps", "max avg reward (step)", "final avg reward", "last 10 evaluations", "first step >= 2000", "wall time"],
               [[r["name"], f"{r['final_step']:,}" + ("" if r["done"] else f" (unfinished, of {r['target']:,})"),
                 f"{r['max']:.2f} ({r['max_step']:,})", f"{r['final']:.2f}", f"{r['last_mean']:.2f}",
                 "-" if r["reach2000"] is None else f"{r['reach2000']:,}", f"{r['wall'] / 60:.1f} min"]
                for g in order for r in groups[g]]),
    ]  # fmt: skip
    if len(td3 := finished_or_all(groups.get("td3", []))) > 1:
        mean, std, step = mean_curve_max(td3)
        lines += ["", f"TD3 over {len(td3)} seeds, the TD3 paper's convention (the maximum of the mean curve, sample std "
                  f"across seeds at that step): {mean:.2f} +- {std:.2f} at step {step:,}."]  # fmt: skip
    lines += bf16_against_fp32(groups)
    if first := [r for r in groups.get("td3", []) if len(r["rewards"]) > 2 and r["steps"][2] == 10000]:
        per_seed = ", ".join(f"seed {r['seed']}: {r['rewards'][2]:.2f}" for r in first)
        lines += ["", f"After the 1e4 random steps (evaluation at step 10,000, before any update): {per_seed}; "
                  f"the paper reports {PAPER['after_random']:.2f}."]  # fmt: skip
    return "\n".join(lines) + "\n"


def bf16_against_fp32(groups: dict[str, list[dict]]) -> list[str]:
    """The bf16 seeds' means less fp32's (TD3's), two independent samples of finished seeds, with Welch's t:
    a seed k of one is not a pair of the other's (the runs part once updates begin)."""
    fp32, bf16 = ([r for r in groups.get(g, []) if r["done"]] for g in ("td3", "bf16"))
    if len(fp32) < 2 or len(bf16) < 2:
        return []
    cells = []
    for key, name in (("max", "max"), ("final", "final"), ("last_mean", f"last {LAST}")):
        ours, ref = [r[key] for r in bf16], [r[key] for r in fp32]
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
    so_far = (
        ""
        if any(r["done"] for r in runs)
        else f" so far (at {min((r['final_step'] for r in runs), default=0):,}+ steps)"
    )
    seeds = f"{len(runs)} seed{'s' * (len(runs) != 1)}" + (
        f", {under_way} more under way" if under_way and not so_far else ""
    )
    rows = [["the paper (one seed)", f"{PAPER['max']:.2f}", f"{PAPER['final']:.2f}"]]
    if runs:
        rows.append(
            [
                f"td3_ant.py, {seeds}: mean of per-seed maxima",
                *(mean_std([r[k] for r in runs], so_far) for k in ("max", "final")),
            ]
        )
    if len(runs) > 1 and not so_far:
        mean, std, step = mean_curve_max(runs)
        rows.append(
            [
                f"td3_ant.py, {seeds}: maximum of the mean curve (the TD3 paper's convention)",
                f"{mean:.2f} +- {std:.2f} at step {step:,}",
                "",
            ]
        )
    return "\n".join(table(["AntBulletEnv-v0, 5e5 steps", "max avg reward", "final avg reward"], rows)) + "\n"  # fmt: skip


def verified_markdown(path: str) -> str:
    """README.md's line on where `verify.py` found committed runs identical: results/verified.csv's rows, per
    CPU model (its family and model number), each run with the step it was checked through."""
    found: dict[tuple[bool, str], list[str]] = {}
    for r in csv.DictReader(open(path)):
        held = r["result"].startswith("identical")
        where = r["run"].rstrip("/").removeprefix("results/").removeprefix("runs/")  # runs_portable_v1/...
        cpu = machine_of_prose({"cpu": r["cpu"]})["cpu"]  # verified.csv names the CPU as verify.py said it
        found.setdefault((held, cpu_label(cpu, short=True)), []).append(
            where + (f" to step {int(r['until']):,}" if held else "")
        )
    said = lambda held: "; ".join(
        f"{cpu}: {', '.join(runs)}" for (h, cpu), runs in found.items() if h == held
    )
    text = f"`verify.py` found runs identical on {said(True) or 'no CPU yet'}"
    return text + (f"; and a difference on {said(False)}" if said(False) else "") + ".\n"


# ---------------------------------------------------------------------------- the Bullet suite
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


def suite_seeds(by_env: dict[str, list[dict]]) -> list[int]:
    """The seeds any environment of the suite has run: one without a folder is one not started yet."""
    return sorted({r["seed"] for runs in by_env.values() for r in runs})


def env_table(env: str, runs: list[dict], seeds: list[int] = ()) -> list[str]:
    """One row per seed (one of `seeds` without a run: not started), their mean +- std at each budget (over
    the seeds that reached it), the reference."""
    columns = [f"{label}: {c}" for label in BUDGETS.values() for c in ("final", "max (step)", f"last {LAST}")]
    cells = lambda s: (
        ["-"] * 3
        if s is None
        else [f"{s['final']:.2f}", f"{s['max']:.2f} ({s['max_step']:,})", f"{s['last_mean']:.2f}"]
    )
    state = lambda r: f"{r['final_step']:,}" + ("" if r["done"] else f" of {r['target']:,} steps, unfinished")
    rows = [
        [
            f"seed {r['seed']}",
            state(r),
            fmt_machines(r),
            hms(r["wall"]),
            *(c for b in BUDGETS for c in cells(at_budget(r, b))),
        ]
        for r in runs
    ]
    rows += [
        [f"seed {k}", "not started", "-", "-", *["-"] * len(columns)]
        for k in sorted(set(seeds) - {r["seed"] for r in runs})
    ]
    counts, means = [], []
    for b, label in BUDGETS.items():
        stats = [s for _, s in reached(runs, b)]
        counts.append(
            f"{label}: "
            + ("no seed yet" if not stats else "1 seed" if len(stats) == 1 else f"mean of {len(stats)} seeds")
        )
        means += [mean_std([s[k] for s in stats]) for k in ("final", "max", "last_mean")]
    rows.append(["mean +- std", "; ".join(counts), "-", "-", *means])
    refs = REFERENCES.get(env, {})
    if fujimoto := refs.get("fujimoto"):
        last10 = refs.get("fujimoto_last10", {})
        rows.append(
            [
                f"reference, not ours: {FUJIMOTO}",
                "-",
                "-",
                "-",
                *(c for b in BUDGETS for c in (fmt_ref(fujimoto.get(b)), "-", fmt_ref(last10.get(b)))),
            ]
        )
    return table(["run", "steps", "CPU", "wall time", *columns], rows)  # fmt: skip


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
    ours, mean, t = float(np.mean(values)), ref[0], welch(values, ref)
    test = f"Welch's t {t[0]:.2f}, {t[1]:.1f} df" if t else "one seed: no t"
    return (
        f"{abs(ours - mean):.2f} {'above' if ours >= mean else 'below'} the reference's mean {mean} ({test})"
    )


def against_reference(env: str, runs: list[dict]) -> list[str]:
    """Per budget: our mean final (and mean last 10) beside the same-hyperparameter reference's mean, with
    Welch's t from both spreads, and which of our seeds end below that mean."""
    refs = REFERENCES.get(env, {})
    finals, lasts, parts = refs.get("fujimoto", {}), refs.get("fujimoto_last10", {}), []
    for b, label in BUDGETS.items():
        if b not in finals or not (these := reached(runs, b)):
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
    last, half, rows = starts[-1], top // 2, []
    for r in runs:
        cells = [quarter_mean(r["steps"], r["rewards"], a, r["final_step"]) for a in starts]
        low = int(np.argmin(np.where(r["steps"] > half, r["rewards"], np.inf)))
        cells.append(f"{r['rewards'][low]:.2f} ({r['steps'][low]:,})" if r["final_step"] >= top else "-")
        t = r["train"]
        rows.append(
            [
                f"seed {r['seed']}",
                *cells,
                *(quarter_mean(t["steps"], t[k], last, r["final_step"]) for k in ("critic_loss", "q_mean")),
            ]
        )
    heads = [f"steps {a:,} to {a + QUARTER:,}" for a in starts]
    heads += [f"lowest after step {half:,} (step)", "critic loss, last quarter", "mean Q1, last quarter"]
    return ["", "**Quarter by quarter.**", "", *table(["run", *heads], rows)]  # fmt: skip


def suite_markdown(by_env: dict[str, list[dict]]) -> str:
    """docs/results.md's suite tables (how they are made is said above them): per environment, each seed,
    the mean at 5e5 and at 1e6 steps, against the reference, quarter by quarter."""
    lines, seeds = [], suite_seeds(by_env)
    for env, runs in by_env.items():
        lines += [
            "",
            f"### {env}",
            "",
            *env_table(env, runs, seeds),
            *against_reference(env, runs),
            *quarter_table(runs),
        ]
    return "\n".join(lines[1:]) + "\n"


def ours_at(runs: list[dict], budget: int, seeds: list[int] = ()) -> str:
    """The README's cell: the final evaluation at `budget`, mean +- std over the seeds that reached it."""
    finals, running = [s["final"] for _, s in reached(runs, budget)], sum(not r["done"] for r in runs)
    waiting = len(set(seeds) - {r["seed"] for r in runs})
    more = (f", {running} unfinished" if running else "") + (f", {waiting} not started" if waiting else "")
    if finals:
        return f"{mean_std(finals)} ({n_seeds(len(finals))}{more})"
    if (steps := max((r["final_step"] for r in runs), default=None)) is None:
        return "not run yet"
    more = f"; {waiting} not started" if waiting else ""
    return f"unfinished ({steps:,} steps{more})" if running else f"finished at {steps:,} steps{more}"


def readme_markdown(by_env: dict[str, list[dict]]) -> str:
    """README.md's suite summary: ours at 1e6 (final, mean +- std over the seeds) beside the TD3 author's
    code on pybullet with the same hyperparameters; the wide tables are docs/results.md's."""
    top, seeds = max(BUDGETS), suite_seeds(by_env)
    envs = ordered(set(by_env) | set(REFERENCES), SUITE_ORDER)
    rows = [
        [
            env,
            ours_at(by_env.get(env, []), top, seeds),
            fmt_ref(REFERENCES.get(env, {}).get("fujimoto", {}).get(top)),
        ]
        for env in envs
    ]
    lines = table(["env", f"td3_ant.py, final at {BUDGETS[top]}", f"{FUJIMOTO}: final"], rows)
    lines += ["", f"Mean +- sample std of the seeds' final evaluations at step {top:,}; the last {LAST}, 5e5, each seed"
              " and other published results: [docs/results.md](docs/results.md#the-bullet-locomotion-suite-at-1e6-steps)."]  # fmt: skip
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- figures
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


# ---------------------------------------------------------------------------- the command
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
        help="a file whose summary and suite blocks are rewritten (docs/results.md)",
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
    blocks = {}  # block -> (file, text): only the files the caller names are written into
    if runs := [r for r in found if not r["suite"]]:  # the Ant experiment and its ablations
        groups: dict[str, list[dict]] = {}
        for r in sorted(runs, key=lambda r: (r["group"], r["seed"])):
            groups.setdefault(r["group"], []).append(r)
        text = summary_markdown(groups)
        with open(os.path.join(args.out, "summary.md"), "w") as f:
            f.write("# Results\n\n" + text)
        plot_td3(groups, os.path.join(args.out, "ant_td3.png"))
        plot_ablations(groups, os.path.join(args.out, "ablations.png"))
        blocks |= {
            "summary": (args.readme, text),
            "ant-readme": (args.readme_main, ant_readme_markdown(groups)),
        }
        verified = os.path.join(os.path.dirname(os.path.abspath(args.runs)), "verified.csv")
        if os.path.exists(verified):
            blocks["verified"] = (args.readme_main, verified_markdown(verified))
        print(text, end="")
    if by_env := suite_runs(found):
        text = suite_markdown(by_env)
        plot_suite(by_env, os.path.join(args.out, "suite.png"))
        plot_suite_training(by_env, os.path.join(args.out, "suite_training.png"))
        blocks |= {"suite": (args.readme, text), "suite-readme": (args.readme_main, readme_markdown(by_env))}
        print("\n" + text, end="")
    for block, (path, text) in blocks.items():
        if path != "none":
            fill(path, block, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
