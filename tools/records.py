"""What the tools share and td3_ant.py does not need: reading a run's record and CSVs, naming its machine
(the labels of the tables and of verify.py's warnings), and the flags that make a recorded run again. Imports
nothing heavy: sweep.py reads records without loading torch."""

from __future__ import annotations

import glob
import json
import os
import platform
import signal

NUMBER_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16")  # td3_ant.NUMBER_FLAGS, for the labels
PORTABLE_V1_COMMIT = "07428e7"  # the last commit whose td3_ant.py runs --numerics portable-v1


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
