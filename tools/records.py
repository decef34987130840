"""What the tools share and td3_ant.py does not need: reading a run's record and CSVs, naming its machine
(the labels of the tables, of verify.py's warnings and of the line on where verify.py found runs identical),
the flags that make a recorded run again, and what plot_results.py writes with (markdown tables, the marked
blocks of a file, figures of the same bytes each time). Imports nothing heavy: sweep.py reads records without
loading torch."""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import platform
import re
import signal

NUMBER_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16")  # td3_ant.NUMBER_FLAGS, for the labels
PORTABLE_V1_COMMIT = "07428e7"  # the last commit whose td3_ant.py runs --numerics portable-v1
# verified.csv names each CPU as verify.py printed it, cpu_label's long form (an emulated CPU: qemu's name, no
# ids): the model name, then its vendor and ids, or "model unknown"
IDS = r"family (?P<family>\d+) model (?P<model>\d+) stepping \d+"
CPU_SAID = re.compile(rf"(?P<model_name>.+) \((?:\S+ (?:{IDS}|model unknown), [^()]*|model unknown)\)")


def read_record(results_prefix: str) -> dict | None:
    """The run record <results_prefix>.json: what the tools read of a run (its log is for people). None if
    there is none, or it is not a td3_ant-run-v2 record (every committed run has one)."""
    try:
        with open(results_prefix + ".json") as f:
            record = json.load(f)
    except (OSError, ValueError):  # half a file cannot be (atomic writes): none, or not ours
        return None
    return record if isinstance(record, dict) and record.get("format") == "td3_ant-run-v2" else None


def read_csvs(results_prefix: str) -> tuple[list[dict], list[dict]]:
    """A run's evaluations (<prefix>.csv) and its training rows per interval (_train.csv; missing: none), by
    their headers, each cell a number (timesteps whole), an empty one None (no update in it). An OSError if
    the evaluations CSV is missing, a ValueError if it is not one td3_ant.py wrote."""
    number = lambda column, cell: None if not cell else int(cell) if column == "timesteps" else float(cell)
    tables = []
    for suffix, needs in ((".csv", "avg_reward"), ("_train.csv", "critic_loss")):
        if suffix == "_train.csv" and not os.path.exists(results_prefix + suffix):
            tables.append([])
            continue
        with open(results_prefix + suffix) as f:
            header, *lines = f.read().splitlines()
        if (columns := header.split(","))[0] != "timesteps" or needs not in columns:
            raise ValueError(f"{results_prefix}{suffix} has the columns {header!r}: not a td3_ant.py CSV")
        tables.append([{k: number(k, x) for k, x in zip(columns, row.split(","))} for row in lines])
    return tables[0], tables[1]


def cpu_label(cpu: dict, short: bool = False) -> str:
    """A record's CPU fields as one line: "AMD EPYC (AuthenticAMD family 26 model 2 stepping 1, avx2 fma
    avx512f)"; short, for tables: "AMD EPYC family 26 model 2 (AVX512)", with the instructions torch used."""
    known = cpu.get("family") is not None
    if short:
        name = cpu["model_name"] + (f" family {cpu['family']} model {cpu['model']}" if known else "")
        return f"{name} ({cpu['torch_capability']})" if cpu.get("torch_capability") else name
    if not known and not cpu.get("flags") and cpu.get("vendor", "unknown") == "unknown":
        return f"{cpu['model_name']} (model unknown)"
    ids = (
        f"family {cpu['family']} model {cpu['model']} stepping {cpu['stepping']}"
        if known
        else "model unknown"
    )
    flags = " ".join(cpu.get("flags", [])) or "none of " + "/".join(NUMBER_FLAGS)
    return f"{cpu['model_name']} ({cpu.get('vendor', 'unknown')} {ids}, {flags})"


def load_run(folder: str) -> dict | None:
    """A run folder's evaluations (results/<policy>_<env>_<seed>.csv) as numpy arrays, its training
    statistics per interval with updates (the train CSV), its name, group, seed and env, its target and CPUs
    (the record); None without evaluations. numpy is imported here: importing records loads nothing heavy."""
    import numpy as np

    found = glob.glob(os.path.join(folder, "results", "*.csv"))
    prefix = min((p[:-4] for p in found if not p.endswith("_train.csv")), default=None)
    if prefix is None:
        return None
    rows, train = read_csvs(prefix)
    if not rows:
        return None
    record = read_record(prefix) or {}
    name = os.path.basename(os.path.abspath(folder))
    env = os.path.basename(prefix).partition("_")[2].rsplit("_", 1)[0]  # <policy>_<env>_<seed>
    m = re.fullmatch(r"(.+)_seed(\d+)", name)
    group = m.group(1) if m else name
    steps = np.array([r["timesteps"] for r in rows])
    target = int(record.get("config", {}).get("max_timesteps", steps[-1]))
    train = [r for r in train if r["critic_loss"] is not None]
    return {
        "name": name,
        "prefix": prefix,
        "env": env,
        "suite": group.startswith(env + "_"),  # sweep.py --envs: <env>_<variant>_seed<k>
        "group": group.removeprefix(env + "_"),
        "seed": int(m.group(2)) if m else 0,
        "steps": steps,
        "rewards": np.array([r["avg_reward"] for r in rows]),
        "final_step": int(steps[-1]),
        "target": target,
        "done": int(steps[-1]) >= target,
        "wall": rows[-1]["wall_seconds"],
        "machines": record.get("machines", []),  # (from_step, cpu, ...) of each stretch; none: not recorded
        "train": {k: np.array([r[k] for r in train]) for k in ("timesteps", "critic_loss", "q_mean")},
    }


def fmt_machines(run: dict) -> str:
    """The CPU a run (load_run's) ran on; if it ran on several, each with the step it ran from."""
    cpus = []
    for m in run["machines"]:
        label = cpu_label(m["cpu"], short=True) if "cpu" in m else "not recorded"
        if not cpus or cpus[-1][1] != label:  # a stretch on the same CPU (another torch, script): one
            cpus.append((m["from_step"], label))
    if not cpus:
        return "not recorded"
    if len(cpus) == 1:
        return cpus[0][1]
    return ", ".join(f"{cpu} from step {step:,}" for step, cpu in cpus)


def verified_markdown(path: str) -> str:
    """README.md's line on where `verify.py` found committed runs identical: verified.csv's rows per CPU model
    ("AMD EPYC family 26 model 2"; an emulated one as verify.py said it), each run to the step checked:
    a run verified again there is said once."""
    found: dict[tuple[bool, str], list[str]] = {}
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        held = r["result"].startswith("identical")
        cpu = r["cpu"]
        said = CPU_SAID.fullmatch(cpu)
        if said:
            ids = {k: int(v) if v else None for k, v in said.groupdict().items() if k != "model_name"}
            cpu = cpu_label({"model_name": said["model_name"], **ids}, short=True)
        where = r["run"].rstrip("/").removeprefix("results/").removeprefix("runs/")  # runs_portable_v1/...
        if held:
            where += f" to step {int(r['until']):,}"
        runs = found.setdefault((held, cpu), [])
        if where not in runs:
            runs.append(where)
    text = f"`verify.py` found runs identical on {verified_runs(found, True) or 'no CPU yet'}"
    if verified_runs(found, False):
        text += f"; and a difference on {verified_runs(found, False)}"
    return text + ".\n"


def verified_runs(found: dict[tuple[bool, str], list[str]], held: bool) -> str:
    """ "CPU: run, run; CPU: run": verified_markdown's runs found identical (held) or not, per CPU."""
    return "; ".join(f"{cpu}: {', '.join(runs)}" for (h, cpu), runs in found.items() if h == held)


def library_label(libraries: dict) -> str:
    """ "torch 2.13.0+cpu, MKL 2024.2, numpy 2.4.6, glibc 2.36" of a record's libraries (what it holds)."""
    names = {"torch": "torch ", "mkl": "MKL ", "numpy": "numpy ", "libc": ""}
    return ", ".join(names[k] + libraries[k] for k in names if k in libraries)


def outside_guarantee(cpu: dict, numerics: str = "portable-v2") -> str:
    """Why portable numerics promise nothing on this CPU (a record's fields; "" if they do): both portable
    sets need x86-64, AVX2 and FMA; portable-v2 holds on Intel and AMD CPUs, portable-v1 between AMD CPUs."""
    if (machine := cpu.get("machine", platform.machine())) not in ("x86_64", "AMD64"):
        return f"a {machine or 'non-x86'} CPU"
    if missing := [f for f in ("avx2", "fma") if f not in cpu.get("flags", [])]:
        return f"a CPU without {' and '.join(missing)}"
    vendor = cpu.get("vendor", "unknown")
    if numerics == "portable-v1" and vendor != "AuthenticAMD":
        return f"a {vendor} CPU (portable-v1 agrees between AMD CPUs only)"
    if vendor not in ("GenuineIntel", "AuthenticAMD"):
        return f"a {vendor} CPU ({numerics} is made for Intel and AMD CPUs)"
    return ""


def openblas_core() -> str:
    """The kernels numpy's OpenBLAS picked for this CPU (OPENBLAS_CORETYPE holds them), "unknown" if not found."""
    import ctypes

    import numpy

    found = glob.glob(
        os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs", "libscipy_openblas*")
    )
    try:
        corename = ctypes.CDLL(found[0]).scipy_openblas_get_corename64_
    except (IndexError, OSError, AttributeError):
        return "unknown"
    corename.restype = ctypes.c_char_p
    return corename().decode()


def config_flags(config: dict) -> list[str]:
    """The td3_ant.py flags that give these Config values: a rerun's, a sweep job's."""
    flags = []
    for key, value in config.items():
        if isinstance(value, bool):
            flags.append(f"--{key}" if value else f"--no-{key}")
        else:
            flags += [f"--{key}", *map(str, value if isinstance(value, list | tuple) else [value])]
    return flags


def killed_with_parent():
    """A function after which the calling process gets SIGKILL when its parent dies (Linux's prctl
    PR_SET_PDEATHSIG; None elsewhere), looked up now: a forked child (Popen's preexec_fn) only calls it."""
    import ctypes
    import sys

    if sys.platform != "linux":
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    return lambda: prctl(1, signal.SIGKILL)


def usage_in_one_line(parser, prog: str):
    """argparse's usage errors as one line on stderr and exit 2, without the usage text."""
    import sys

    parser.error = lambda message: (sys.stderr.write(f"{prog}: error: {message}\n"), sys.exit(2))
    return parser


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:  # a real-time signal has no name
        return f"signal {number}"


# ------------------------------------------------------------------------ what plot_results.py writes with
def ordered(names, known) -> list[str]:
    """`names` in the order of `known`, then the unknown ones sorted."""
    known = list(known)
    return sorted(names, key=lambda n: (known.index(n) if n in known else len(known), n))


def table(head: list, rows: list[list]) -> list[str]:
    """The one table writer: a markdown table's header, its rule and a line per row."""
    lines = ["| " + " | ".join(map(str, cells)) + " |" for cells in [head, *rows]]
    return [lines[0], "|---" * len(head) + "|", *lines[1:]]


def n_seeds(n: int) -> str:
    """ "1 seed", "2 seeds"."""
    return f"{n} seed" + ("s" if n != 1 else "")


def fill_block(path: str, start: str, end: str, text: str) -> None:
    """The one way plot_results.py writes into a file: what its markers `start` and `end` hold becomes `text`
    (without both markers the file is left as it is)."""
    with open(path) as f:
        doc = f.read()
    if start not in doc or end not in doc:
        return
    head, rest = doc.split(start, 1)
    with open(path, "w") as f:
        f.write(head + start + "\n" + text + end + rest.split(end, 1)[1])


def figure(path: str, n: int, cols: int, panel: tuple, draw, title: str = "", **kw) -> None:
    """A figure of `n` panels, `cols` a row, each `panel` inches (w, h); draw(i, ax) draws panel i, the
    rest of the grid stays blank. Saved without a date or version, so the same runs give the same bytes."""
    from matplotlib.figure import Figure  # here: a tool that imports this module needs none

    rows = max(1, math.ceil(n / cols))
    fig = Figure(figsize=(panel[0] * cols, panel[1] * rows), dpi=100)
    axes = fig.subplots(nrows=rows, ncols=cols, squeeze=False, **kw)
    for i, ax in enumerate(axes.flat[:n]):
        draw(i, ax)
    for ax in axes.flat[n:]:  # the rest of the grid
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
