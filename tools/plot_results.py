#!/usr/bin/env python3
"""Tables and figures of the committed runs, from their run records and CSVs alone, the same bytes each time.

    python tools/plot_results.py --run DIR   # one run's evaluations, critic loss and Q: DIR/results/<run>.png
    python tools/plot_results.py             # reads results/runs/*, writes results/summary.md and the PNGs
    python tools/plot_results.py --readme docs/results.md --readme_main README.md   # and fills their tables

A folder <group>_seed<k> is a run of the Ant experiment (group td3: the paper's; the others: ablations), a
folder <env>_<variant>_seed<k> one of the Bullet suite (`tools/sweep.py --envs`). docs/results.md says what
each table means.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import re
import sys

import numpy as np

from records import cpu_label, read_csvs, read_record
from sweep import VARIANTS

PAPER = {"max": 2364.48, "max_step": 450323, "final": 2271.71, "after_random": 139.58}
GROUP_TITLES = {name: title for name, (_, title) in VARIANTS.items()}  # sweep.py's variant table
LAST = 10  # evaluations averaged for the "last 10" column: one evaluation alone is noisy (see buffer20k)
# LAST and BUDGETS are also said in words: docs/results.md above the summary block, README.md below the suite's
BLOCKS = {  # the marked blocks this fills: name -> (start, end); --readme has the first two, --readme_main the rest
    name: (f"<!-- {name}:start -->", f"<!-- {name}:end -->")
    for name in ("summary", "suite", "ant-readme", "verified", "suite-readme")
}
SUITE_ORDER = ("HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "AntBulletEnv-v0")
BUDGETS = {500_000: "5e5", 1_000_000: "1e6"}  # the suite's tables at each: the run's CSV cut there
QUARTER = 250_000  # the quarter tables' width: the evaluations at steps in (k * QUARTER, (k + 1) * QUARTER]
# The TD3 author's code (sfujim/TD3) with its defaults, run on pybullet by the fork github.com/georgesung/TD3
# (learning_curves/*.npy, 10 seeds): mean +- sample std of the final evaluation (fujimoto) and of the last 10
# (fujimoto_last10), at 5e5 and 1e6 steps (tools/benchmarks/references.py); other published results:
# docs/results.md.
REFERENCES = {
    "AntBulletEnv-v0": {"fujimoto": {500_000: (1975, 597), 1_000_000: (2712, 222)}, "fujimoto_last10": {500_000: (1838, 640), 1_000_000: (2704, 237)}},
    "HalfCheetahBulletEnv-v0": {"fujimoto": {500_000: (1755, 592), 1_000_000: (2165, 528)}, "fujimoto_last10": {500_000: (1733, 581), 1_000_000: (2143, 543)}},
    "HopperBulletEnv-v0": {"fujimoto": {500_000: (2121, 309), 1_000_000: (2431, 249)}, "fujimoto_last10": {500_000: (2126, 307), 1_000_000: (2348, 244)}},
    "Walker2DBulletEnv-v0": {"fujimoto": {500_000: (1394, 459), 1_000_000: (1392, 643)}, "fujimoto_last10": {500_000: (1419, 363), 1_000_000: (1556, 409)}},
}  # fmt: skip
REFERENCE_SEEDS = 10  # georgesung/TD3's seeds, of which REFERENCES' fujimoto entries are mean and std
FUJIMOTO = "TD3 author's code on pybullet (georgesung/TD3, 10 seeds)"
VERIFIED = os.path.join("measurements", "verified.csv")  # verify.py --append_to's rows, beside --runs
# verified.csv names each CPU as verify.py printed it, records.cpu_label's long form (an emulated CPU: qemu's
# name, no ids): the model name, then its vendor and ids, or "model unknown"
IDS = r"family (?P<family>\d+) model (?P<model>\d+) stepping \d+"
CPU_SAID = re.compile(rf"(?P<model_name>.+) \((?:\S+ (?:{IDS}|model unknown), [^()]*|model unknown)\)")
SUMMARY_HEAD = (
    "# Results\n\nMade by `python tools/plot_results.py` from the CSVs under `results/runs/`; what the tables"
    " mean: [../docs/results.md](../docs/results.md#the-generated-tables).\n\n"
)


# ---------------------------------------------------------------------------- reading the runs
def stats(steps: np.ndarray, rewards: np.ndarray) -> dict:
    """The maximum evaluation and its step, the final one, and the mean of the last LAST."""
    best = int(np.argmax(rewards))
    return {"max": float(rewards[best]), "max_step": int(steps[best]), "final": float(rewards[-1]),
            "last_mean": float(rewards[-LAST:].mean())}  # fmt: skip


def at_budget(run: dict, budget: int) -> dict | None:
    """The run's statistics with its CSV cut at step `budget`; None if it has not reached it."""
    if run["final_step"] < budget:
        return None
    keep = run["steps"] <= budget
    return stats(run["steps"][keep], run["rewards"][keep])


def read_run(folder: str) -> dict | None:
    """A run's evaluations (results/<policy>_<env>_<seed>.csv) and their statistics, its training statistics
    per interval with updates (the train CSV), its target and CPUs (the record); None without evaluations."""
    found = glob.glob(os.path.join(folder, "results", "*.csv"))
    prefix = min((p[:-4] for p in found if not p.endswith("_train.csv")), default=None)
    if prefix is None or not (evaluations := read_csvs(prefix))[0]:
        return None
    (rows, train), record = evaluations, read_record(prefix) or {}
    name = os.path.basename(os.path.abspath(folder))
    env = os.path.basename(prefix).partition("_")[2].rsplit("_", 1)[0]  # <policy>_<env>_<seed>
    m = re.fullmatch(r"(.+)_seed(\d+)", name)
    group = m.group(1) if m else name
    steps, rewards, walls = (
        np.array([r[k] for r in rows]) for k in ("timesteps", "avg_reward", "wall_seconds")
    )
    reach = np.nonzero(rewards >= 2000)[0]
    target = int(record.get("config", {}).get("max_timesteps", steps[-1]))
    train = [r for r in train if r["critic_loss"] is not None]
    return stats(steps, rewards) | {
        "name": name, "prefix": prefix, "env": env, "suite": group.startswith(env + "_"),  # sweep.py --envs: <env>_<variant>_seed<k>
        "group": group.removeprefix(env + "_"), "seed": int(m.group(2)) if m else 0, "steps": steps,
        "rewards": rewards, "final_step": int(steps[-1]), "target": target, "done": int(steps[-1]) >= target,
        "reach2000": int(steps[reach[0]]) if len(reach) else None, "wall": walls[-1],
        "machines": record.get("machines", []),  # (from_step, cpu, ...) of each stretch; none: not recorded
        "train": {k: np.array([r[k] for r in train]) for k in ("timesteps", "critic_loss", "q_mean")},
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
    v = np.array(values, dtype=float)
    if not len(v):
        return "-"
    return (f"{v.mean():.2f} +- {v.std(ddof=1):.2f}" if len(v) > 1 else f"{v[0]:.2f}") + more


def fmt_ref(ref: tuple | None) -> str:
    return "-" if ref is None else f"{ref[0]} +- {ref[1]}"


def hms(seconds: float) -> str:
    """h:mm:ss, hours past 24 too, rounded to the second: the wall time column (here, not td3_ant.py's:
    the tables load no torch)."""
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def n_seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n != 1 else "")


def fill(path: str, block: str, text: str) -> None:
    """The one way a file is written into: `text` replaces what its `block` markers hold (none: no change)."""
    (start, end), doc = BLOCKS[block], open(path).read()
    if start in doc and end in doc:
        head, rest = doc.split(start, 1)
        with open(path, "w") as f:
            f.write(head + start + "\n" + text + end + rest.split(end, 1)[1])


# ---------------------------------------------------------------------------- the Ant experiment
def group_row(title: str, runs: list[dict]) -> list:
    running, counted = sum(not r["done"] for r in runs), finished_or_all(runs)
    seeds = f"{len(runs) - running}" + (
        f" (+{running} unfinished, not counted)" if running and len(counted) < len(runs) else " (all unfinished)" if running else ""
    )  # fmt: skip
    so_far = " so far" if running and not any(r["done"] for r in counted) else ""
    reached = [r["reach2000"] for r in counted if r["reach2000"] is not None]
    when = f", mean step {np.mean(reached):,.0f}" if len(reached) > 1 else f", step {reached[0]:,}" if reached else ""  # fmt: skip
    cells = [mean_std([r[k] for r in counted], so_far) for k in ("max", "final", "last_mean")]
    return [title, seeds, *cells, f"{len(reached)}/{len(counted)} runs{when}"]


def summary_markdown(groups: dict[str, list[dict]]) -> str:
    order = ordered(groups, GROUP_TITLES)  # the paper's setting first, then the variants in sweep.py's order
    paper = ["the paper (one seed)", 1, f"{PAPER['max']:.2f} (near step {PAPER['max_step']:,})", f"{PAPER['final']:.2f}", "-", "-"]  # fmt: skip
    lines = [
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


def welch(values: list[float], ref: tuple, n_ref: int = REFERENCE_SEEDS) -> tuple[float, float] | None:
    """Welch's t of our mean minus a reference's (mean, std over `n_ref` seeds), and its degrees of freedom
    (Welch-Satterthwaite); None for one seed of ours: no spread to estimate."""
    if len(values) < 2:
        return None
    ours, theirs = np.var(values, ddof=1) / len(values), ref[1] ** 2 / n_ref
    t = (np.mean(values) - ref[0]) / np.sqrt(ours + theirs)
    df = (ours + theirs) ** 2 / (ours**2 / (len(values) - 1) + theirs**2 / (n_ref - 1))
    return float(t), float(df)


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
    return ["", f"bf16 ({len(bf16)} seeds) less fp32 ({len(fp32)} seeds), the group means: {'; '.join(cells)}."]  # fmt: skip


def mean_curve_max(runs: list[dict]) -> tuple[float, float, int]:
    """The TD3 paper's convention: the maximum of the mean curve over seeds, the sample std across seeds at
    that step, and the step."""
    stack = np.stack([r["rewards"][: min(len(r["rewards"]) for r in runs)] for r in runs])
    best = int(np.argmax(stack.mean(0)))
    return float(stack.mean(0)[best]), float(stack[:, best].std(ddof=1)), int(runs[0]["steps"][best])


def ant_readme_markdown(groups: dict[str, list[dict]]) -> str:
    """README.md's paper table: the paper's maximum and final beside td3_ant.py's seeds (finished ones; while
    none is, those under way, marked so far)."""
    td3 = groups.get("td3", [])
    runs, under_way = finished_or_all(td3), sum(not r["done"] for r in td3)
    done = any(r["done"] for r in runs)
    so_far = "" if done else f" so far (at {min((r['final_step'] for r in runs), default=0):,}+ steps)"
    seeds = n_seeds(len(runs)) + (f", {under_way} more under way" if under_way and done else "")
    rows = [["the paper (one seed)", f"{PAPER['max']:.2f}", f"{PAPER['final']:.2f}"]]
    if runs:
        maxima = [mean_std([r[k] for r in runs], so_far) for k in ("max", "final")]
        rows.append([f"td3_ant.py, {seeds}: mean of per-seed maxima", *maxima])
    if len(runs) > 1 and done:
        mean, std, step = mean_curve_max(runs)
        convention = f"td3_ant.py, {seeds}: maximum of the mean curve (the TD3 paper's convention)"
        rows.append([convention, f"{mean:.2f} +- {std:.2f} at step {step:,}", ""])
    return "\n".join(table(["AntBulletEnv-v0, 5e5 steps", "max avg reward", "final avg reward"], rows)) + "\n"


def verified_markdown(path: str) -> str:
    """README.md's line on where `verify.py` found committed runs identical: the rows of
    results/measurements/verified.csv, per CPU model (its family and model number), each run with the step it
    was checked through."""
    found: dict[tuple[bool, str], list[str]] = {}
    for r in csv.DictReader(open(path)):
        held = r["result"].startswith("identical")
        where = r["run"].rstrip("/").removeprefix("results/").removeprefix("runs/")  # runs_portable_v1/...
        runs = found.setdefault((held, verified_cpu(r["cpu"])), [])
        runs.append(where + (f" to step {int(r['until']):,}" if held else ""))
    said = lambda held: "; ".join(f"{cpu}: {', '.join(runs)}" for (h, cpu), runs in found.items() if h == held)  # fmt: skip
    text = f"`verify.py` found runs identical on {said(True) or 'no CPU yet'}"
    return text + (f"; and a difference on {said(False)}" if said(False) else "") + ".\n"


def verified_cpu(said: str) -> str:
    """A verified.csv CPU as the tables name it (cpu_label's short form): "AMD EPYC family 26 model 2"; an
    emulated one as verify.py said it."""
    if not (m := CPU_SAID.fullmatch(said)):
        return said
    ids = {k: int(v) if v else None for k, v in m.groupdict().items() if k != "model_name"}
    return cpu_label({"model_name": m["model_name"], **ids}, short=True)


# ---------------------------------------------------------------------------- the Bullet suite
def suite_runs(found: list[dict]) -> dict[str, list[dict]]:
    """The suite's TD3 runs (folders <env>_td3_seed<k>) by environment, in SUITE_ORDER, seeds in order."""
    by_env: dict[str, list[dict]] = {}
    for r in sorted(found, key=lambda r: r["seed"]):
        if r["suite"] and r["group"] == "td3":
            by_env.setdefault(r["env"], []).append(r)
    return {env: by_env[env] for env in ordered(by_env, SUITE_ORDER)}


def reached(runs: list[dict], budget: int) -> list[tuple[dict, dict]]:
    """(run, its statistics at `budget`) of each run that has reached the budget."""
    return [(r, s) for r in runs if (s := at_budget(r, budget))]


def suite_seeds(by_env: dict[str, list[dict]]) -> list[int]:
    """The seeds any environment of the suite has run: one without a folder is one not started yet."""
    return sorted({r["seed"] for runs in by_env.values() for r in runs})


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


def env_table(env: str, runs: list[dict], seeds: list[int] = ()) -> list[str]:
    """One row per seed (one of `seeds` without a run: not started), their mean +- std at each budget (over
    the seeds that reached it), the reference."""
    columns = [f"{label}: {c}" for label in BUDGETS.values() for c in ("final", "max (step)", f"last {LAST}")]
    cells = lambda s: [f"{s['final']:.2f}", f"{s['max']:.2f} ({s['max_step']:,})", f"{s['last_mean']:.2f}"] if s else ["-"] * 3  # fmt: skip
    state = lambda r: f"{r['final_step']:,}" + ("" if r["done"] else f" of {r['target']:,} steps, unfinished")
    rows = [[f"seed {r['seed']}", state(r), fmt_machines(r), hms(r["wall"]), *(c for b in BUDGETS for c in cells(at_budget(r, b)))]
            for r in runs]  # fmt: skip
    missing = sorted(set(seeds) - {r["seed"] for r in runs})
    rows += [[f"seed {k}", "not started", "-", "-", *["-"] * len(columns)] for k in missing]
    counts, means = [], []
    for b, label in BUDGETS.items():
        got = [s for _, s in reached(runs, b)]
        counts.append(f"{label}: " + ("no seed yet" if not got else "1 seed" if len(got) == 1 else f"mean of {len(got)} seeds"))  # fmt: skip
        means += [mean_std([s[k] for s in got]) for k in ("final", "max", "last_mean")]
    rows.append(["mean +- std", "; ".join(counts), "-", "-", *means])
    if fujimoto := REFERENCES.get(env, {}).get("fujimoto"):
        last10 = REFERENCES[env].get("fujimoto_last10", {})
        refs = [c for b in BUDGETS for c in (fmt_ref(fujimoto.get(b)), "-", fmt_ref(last10.get(b)))]
        rows.append([f"reference, not ours: {FUJIMOTO}", "-", "-", "-", *refs])
    return table(["run", "steps", "CPU", "wall time", *columns], rows)


def gap_to(values: list[float], ref: tuple) -> str:
    """How far our mean of `values` lies from a reference's (mean, std): above or below, and Welch's t."""
    ours, mean, t = float(np.mean(values)), ref[0], welch(values, ref)
    test = f"Welch's t {t[0]:.2f}, {t[1]:.1f} df" if t else "one seed: no t"
    return f"{abs(ours - mean):.2f} {'above' if ours >= mean else 'below'} the reference's mean {mean} ({test})"  # fmt: skip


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


def quarter_table(runs: list[dict]) -> list[str]:
    """Per seed, how its run went: the mean evaluation of each quarter of the largest budget, the lowest
    evaluation in its second half, and the training statistics of its last quarter ("-": not reached yet)."""
    top = max(BUDGETS)
    starts, half, rows = range(0, top, QUARTER), top // 2, []

    def quarter(steps, values, start, run):  # the mean of the values at steps (start, start + QUARTER]
        keep = (steps > start) & (steps <= start + QUARTER)
        return "-" if run["final_step"] < start + QUARTER or not keep.any() else f"{values[keep].mean():.2f}"

    for r in runs:
        low = int(np.argmin(np.where(r["steps"] > half, r["rewards"], np.inf)))
        lowest = f"{r['rewards'][low]:.2f} ({r['steps'][low]:,})" if r["final_step"] >= top else "-"
        t = r["train"]
        rows.append([f"seed {r['seed']}", *(quarter(r["steps"], r["rewards"], a, r) for a in starts), lowest,
                     *(quarter(t["timesteps"], t[k], starts[-1], r) for k in ("critic_loss", "q_mean"))])  # fmt: skip
    heads = [f"steps {a:,} to {a + QUARTER:,}" for a in starts]
    heads += [f"lowest after step {half:,} (step)", "critic loss, last quarter", "mean Q1, last quarter"]
    return ["", "**Quarter by quarter.**", "", *table(["run", *heads], rows)]


def suite_markdown(by_env: dict[str, list[dict]]) -> str:
    """docs/results.md's suite tables (how they are made is said above them): per environment, each seed,
    the mean at 5e5 and at 1e6 steps, against the reference, quarter by quarter."""
    lines, seeds = [], suite_seeds(by_env)
    for env, runs in by_env.items():
        lines += ["", f"### {env}", "", *env_table(env, runs, seeds)]
        lines += against_reference(env, runs) + quarter_table(runs)
    return "\n".join(lines[1:]) + "\n"


def ours_at(runs: list[dict], budget: int, seeds: list[int] = ()) -> str:
    """The README's cell: the final evaluation at `budget`, mean +- std over the seeds that reached it."""
    finals, running = [s["final"] for _, s in reached(runs, budget)], sum(not r["done"] for r in runs)
    waiting = len(set(seeds) - {r["seed"] for r in runs})
    more = (f", {running} unfinished" if running else "") + (f", {waiting} not started" if waiting else "")
    if finals:
        return f"{mean_std(finals)} ({n_seeds(len(finals))}{more})"
    if not runs:
        return "not run yet"
    steps, more = max(r["final_step"] for r in runs), f"; {waiting} not started" if waiting else ""
    return f"unfinished ({steps:,} steps{more})" if running else f"finished at {steps:,} steps{more}"


def readme_markdown(by_env: dict[str, list[dict]]) -> str:
    """README.md's suite summary: ours at 1e6 (final, mean +- std over the seeds) beside the TD3 author's
    code on pybullet with the same hyperparameters; the wide tables are docs/results.md's."""
    top, seeds = max(BUDGETS), suite_seeds(by_env)
    rows = [[env, ours_at(by_env.get(env, []), top, seeds), fmt_ref(REFERENCES.get(env, {}).get("fujimoto", {}).get(top))]
            for env in ordered(set(by_env) | set(REFERENCES), SUITE_ORDER)]  # fmt: skip
    return (
        "\n".join(table(["env", f"td3_ant.py, final at {BUDGETS[top]}", f"{FUJIMOTO}: final"], rows)) + "\n"
    )


# ---------------------------------------------------------------------------- figures
def figure(path: str, n: int, cols: int, panel: tuple, draw, title: str = "", **kw) -> None:
    """A figure of `n` panels, `cols` a row, each `panel` inches (w, h); draw(i, ax) draws panel i, the
    rest of the grid stays blank. Saved without a date or version, so the same runs give the same bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = max(1, -(-n // cols))
    size = (panel[0] * cols, panel[1] * rows)
    fig, axes = plt.subplots(nrows=rows, ncols=cols, figsize=size, dpi=100, squeeze=False, **kw)
    for i, ax in enumerate(axes.flat):
        if i < n:
            draw(i, ax)
        else:
            ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def draw_group(ax, runs: list[dict], color: str, name: str) -> None:
    """Mean over the runs and a +-std band (none for one seed), on their common steps."""
    n = min(len(r["rewards"]) for r in runs)
    stack = np.stack([r["rewards"][:n] for r in runs])
    mean, std = stack.mean(0), stack.std(0, ddof=1) if len(runs) > 1 else np.zeros(n)
    who = f"mean of {len(runs)} seeds" if len(runs) > 1 else f"seed {runs[0]['seed']}"
    ax.plot(runs[0]["steps"][:n], mean, color=color, linewidth=1.2, label=f"{name}: {who}")
    ax.fill_between(runs[0]["steps"][:n], mean - std, mean + std, color=color, alpha=0.2, linewidth=0)


def short_title(group: str) -> str:
    return GROUP_TITLES.get(group, group).split(" (`")[0]


def finish_axes(ax, legend_size: int, paper: bool = True, legend: str = "upper left") -> None:
    """The paper's maximum as a line (the Ant's panels), the legend and the grid."""
    if paper:
        label = f"the paper's max, {PAPER['max']}"
        ax.axhline(PAPER["max"], color="gray", linestyle="--", linewidth=1, label=label)
    ax.legend(loc=legend, fontsize=legend_size)
    ax.grid(alpha=0.3)


def plot_td3(groups: dict[str, list[dict]], path: str) -> None:
    """The paper's experiment over seeds, seed 0 (the paper's seed) on its own."""

    def draw(_, ax):
        if runs := finished_or_all(groups.get("td3", [])):
            draw_group(ax, runs, "C0", short_title("td3"))
            for r in [r for r in runs if r["seed"] == 0][:1]:
                ax.plot(r["steps"], r["rewards"], color="k", linewidth=0.8, label="seed 0")
        finish_axes(ax, 8)
        ax.set(xlabel="environment steps", ylabel="average evaluation reward (10 episodes)")
        ax.set_title("TD3 on AntBulletEnv-v0")

    figure(path, 1, 1, (8, 4.8), draw)


def plot_ablations(groups: dict[str, list[dict]], path: str) -> None:
    """One panel per ablation, each beside TD3, on shared axes: six curves in one panel cannot be read."""
    names = ordered([g for g in groups if g != "td3"], GROUP_TITLES)
    cols = 3 if len(names) > 2 else max(len(names), 1)
    td3 = finished_or_all(groups.get("td3", []))

    def draw(i, ax):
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

    title = "TD3 on AntBulletEnv-v0 and each ablation (mean and +-std band over seeds)"
    figure(path, len(names), cols, (4.4, 3.4), draw, title, sharex=True, sharey=True)


def draw_env(ax, env: str, runs: list[dict]) -> None:
    """One environment's panel: each seed faint, the mean and +-std band of the finished ones (as in the
    tables; a run still going would cut the mean at its last step), the reference's final value."""
    faint = {"color": "C0", "linewidth": 0.6, "alpha": 0.3}
    for i, r in enumerate(runs):  # one legend entry for them all ("_" is left out of it)
        ax.plot(r["steps"], r["rewards"], **faint, label="_" if i else "each seed")
    draw_group(ax, finished_or_all(runs), "C0", "TD3")
    top, going = max(BUDGETS), sum(not r["done"] for r in runs)
    if ref := REFERENCES.get(env, {}).get("fujimoto", {}).get(top):
        label = f"TD3 author's code (georgesung/TD3): {ref[0]} at {BUDGETS[top]}"
        ax.axhline(ref[0], color="gray", linestyle="--", linewidth=1, label=label)
    ax.set_xlim(0, max(r["target"] for r in runs))
    ax.set_title(f"{env} ({n_seeds(len(runs))}" + (f", {going} unfinished)" if going else ")"), fontsize=10)
    ax.set(xlabel="environment steps", ylabel="average evaluation reward")
    finish_axes(ax, 7, paper=False, legend="lower right")  # the curves rise: that corner stays empty


def plot_suite(by_env: dict[str, list[dict]], path: str) -> None:
    """One panel per environment, two per row: their rewards differ in scale, so no shared y axis."""
    title = "TD3 (td3_ant.py) on the Bullet locomotion suite: each seed, mean and +-std band over the finished ones"
    envs = list(by_env)
    draw = lambda i, ax: draw_env(ax, envs[i], by_env[envs[i]])
    figure(path, len(envs), min(len(envs), 2), (5.2, 3.8), draw, title)


def plot_training(by_row: dict[str, list[dict]], path: str, title: str = "") -> None:
    """Where seeds differ: a row per name (an environment, or one run), each run's evaluations, critic loss and
    mean Q1(s, a) over steps (its train CSV's means per evaluation interval), each seed in its own color."""
    columns = (
        ("average evaluation reward", None),
        ("critic loss", "critic_loss"),
        ("mean Q1(s, a)", "q_mean"),
    )
    names, width = list(by_row), len(columns)

    def draw(i, ax):
        name, (label, key) = names[i // width], columns[i % width]
        runs = by_row[name]
        for r in runs:
            xs, ys = (r["steps"], r["rewards"]) if key is None else (r["train"]["timesteps"], r["train"][key])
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


def plot_run(folder: str) -> int:
    """One run, finished or still going, drawn as a row of the suite's training figure (its x axis to the run's
    max_timesteps, so a run under way shows how far it has come): <run>.png beside its CSV."""
    if not (r := read_run(folder)):
        sys.stderr.write(f"plot_results.py: error: no run CSV with evaluations under {folder}/results\n")
        return 2
    plot_training({f"{r['name']} ({os.path.basename(r['prefix'])})": [r]}, r["prefix"] + ".png")
    print(f"wrote {r['prefix']}.png")
    return 0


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
    out = lambda name: os.path.join(args.out, name)
    blocks, groups = {}, {}  # block -> (the file the caller named, its text); the Ant runs by group
    for r in sorted((r for r in found if not r["suite"]), key=lambda r: (r["group"], r["seed"])):
        groups.setdefault(r["group"], []).append(r)
    if groups:
        text = summary_markdown(groups)
        with open(out("summary.md"), "w") as f:
            f.write(SUMMARY_HEAD + text)
        plot_td3(groups, out("ant_td3.png"))
        plot_ablations(groups, out("ablations.png"))
        blocks |= {
            "summary": (args.readme, text),
            "ant-readme": (args.readme_main, ant_readme_markdown(groups)),
        }
        verified = os.path.join(os.path.dirname(os.path.abspath(args.runs)), VERIFIED)
        if os.path.exists(verified):
            blocks["verified"] = (args.readme_main, verified_markdown(verified))
        print(text, end="")
    if by_env := suite_runs(found):
        text = suite_markdown(by_env)
        plot_suite(by_env, out("suite.png"))
        plot_training(
            by_env,
            out("suite_training.png"),
            "TD3 on the Bullet suite, seed by seed: evaluations and training statistics",
        )
        blocks |= {"suite": (args.readme, text), "suite-readme": (args.readme_main, readme_markdown(by_env))}
        print("\n" + text, end="")
    for block, (path, text) in blocks.items():
        if path != "none":
            fill(path, block, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
