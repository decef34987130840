"""What td3_ant.py, sweep.py, watch.py, plot_results.py and the benchmarks share that is not reinforcement
learning: one-line errors, durations, numbers on the command line, atomic writes, run locks, weights-only
loads, run records, file-descriptor redirection, the numerics and facts about this CPU, and the evaluation
worker. Imports nothing heavy (sweep.py and the tests import it without torch)."""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import dataclasses
import errno
import fcntl
import hashlib
import io
import json
import math
import multiprocessing as mp
import os
import pickle
import platform
import queue
import re
import signal
import sys


class UsageError(ValueError):
    """Bad input, refused before anything is written: `<tool>: error: <message>` on stderr, exit 2; the one
    type td3_ant.py, verify.py, sweep.py, watch.py and plot_results.py raise for it."""


def error_line(e: BaseException) -> str:
    """An exception as one line: its type and the first line of its message."""
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:200]}" if text else type(e).__name__


def hms(seconds: float) -> str:
    """h:mm:ss, hours past 24 too."""
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def eta(remaining: float, rate: float | None) -> str:
    """ "ETA h:mm:ss" for `remaining` at `rate` per second, "ETA ?" without a rate: td3_ant.py's and sweep.py's."""
    return f"ETA {hms(remaining / rate)}" if rate else "ETA ?"


def progress_line(step: int, total: int, wall: float, rate: float | None, means: tuple) -> str:
    """td3_ant.py's line after each evaluation: steps, wall time, speed, ETA and the means given."""
    line = f"Progress: {step}/{total} steps ({100 * step / total:.1f}%) | elapsed {hms(wall)}"
    line += f" | {rate or 0:.0f} steps/s | {eta(total - step, rate)}"
    names = ("critic loss", "actor loss", "Q")
    return line + "".join(f" | {k} {v:.2f}" for k, v in zip(names, means) if v is not None)


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:  # a real-time signal has no name
        return f"signal {number}"


def usage_in_one_line(parser: argparse.ArgumentParser, prog: str) -> argparse.ArgumentParser:
    """argparse's usage errors as one line on stderr and exit 2, without the usage text."""
    parser.error = lambda message: (sys.stderr.write(f"{prog}: error: {message}\n"), sys.exit(2))
    return parser


def config_flags(config: dict) -> list[str]:
    """The command-line flags that give these Config values (`config_parser`'s): a resume's, a rerun's."""
    flags = []
    for key, value in config.items():
        if isinstance(value, bool):
            flags.append(f"--{key}" if value else f"--no-{key}")
        else:
            flags += [f"--{key}", *map(str, value if isinstance(value, list | tuple) else [value])]
    return flags


def config_parser(cls, description: str, prog: str, only: dict | None = None) -> argparse.ArgumentParser:
    """A flag per field of the dataclass `cls` (td3_ant.Config), or per field named in `only` with the help
    given there (None: the field's own): its help, choices and metavar, its default shown; bools as
    --x/--no-x, tuples as that many whole numbers, ints and floats read by `parse_number`. A flag not given
    is absent from the parsed namespace, so the caller knows which were given."""
    parser = usage_in_one_line(argparse.ArgumentParser(description=description, allow_abbrev=False), prog)
    whole, real = (lambda t: parse_number(t, True)), (lambda t: parse_number(t, False))
    for f in (f for f in dataclasses.fields(cls) if only is None or f.name in only):
        shown = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
        kw = {"help": f.metadata["help"] + ("" if f.default is None else f" (default: {shown})")}
        kw["help"] = (only or {}).get(f.name) or kw["help"]
        if f.type == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif isinstance(f.default, tuple):
            kw.update(type=whole, nargs=len(f.default), metavar=f.metadata.get("metavar"))
        else:
            kw.update(type={"int": whole, "float": real}.get(f.type, str), choices=f.metadata.get("choices"))
        parser.add_argument(f"--{f.name}", default=argparse.SUPPRESS, **kw)
    return parser


@contextlib.contextmanager
def fds_redirected(target: int, fds: tuple[int, ...]):
    """Meanwhile, what this process (its C libraries included) writes on `fds` goes to the fd `target`."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    for fd in fds:
        os.dup2(target, fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, copy in zip(fds, saved):
            os.dup2(copy, fd)
            os.close(copy)


@contextlib.contextmanager
def c_output_silenced(fd: int):
    """pybullet's C code prints to fd 1 and 2 (on each connect, on import): keep it out of log and errors."""
    with open(os.devnull, "w") as devnull, fds_redirected(devnull.fileno(), (fd,)):
        yield


def killed_with_parent():
    """A function after which the calling process gets SIGKILL when its parent dies (Linux's prctl
    PR_SET_PDEATHSIG; None elsewhere), looked up now: a forked child (Popen's preexec_fn) only calls it."""
    if sys.platform != "linux":
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    return lambda: prctl(1, signal.SIGKILL)


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity), else the machine's."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def sha256_of(path: str) -> str:
    """The first 12 hex digits of a file's sha256."""
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:12]


def memory_refusal(cfg, obs_dim: int, act_dim: int) -> str:
    """Why a replay buffer or networks of `cfg` do not fit in the memory this run can have ("" if they do)."""
    params = lambda n_in, n_out: sum((a + 1) * b for a, b in zip((n_in, *cfg.hidden), (*cfg.hidden, n_out)))
    nets = params(obs_dim, act_dim) + (2 if cfg.twin else 1) * params(obs_dim + act_dim, 1)
    nets *= 4 * 5  # bytes: weights, gradients, Adam's two moments, targets
    replay = 4 * cfg.buffer_size * (2 * obs_dim + act_dim + 2)  # bytes: rows [s | a | r | not_done | s']
    free = available_memory()
    gb = lambda n: f"{n / 1e9:.3g} GB"
    for need, what in ((replay, f"--buffer_size {cfg.buffer_size} needs {{}} of replay memory"),
                       (nets, f"--hidden {' '.join(map(str, cfg.hidden))} needs {{}} for the networks"),
                       (replay + nets, "the replay buffer and the networks need {} together")):  # fmt: skip
        if free is not None and need > free:
            return f"{what.format(gb(need))}; this run can have {gb(free)}"
    return ""


CGROUP_V2 = ("memory.max", "memory.current", "inactive_file")  # limit, usage, page cache it can drop
CGROUP_V1 = ("memory.limit_in_bytes", "memory.usage_in_bytes", "total_inactive_file")


def available_memory(proc: str = "/proc", cgroups: str = "/sys/fs/cgroup") -> int | None:
    """Bytes this process can have without swapping or its memory cgroup's OOM killer (a container, a
    cluster's job): the least of MemAvailable and each limit less its working set; None where not known."""
    free = []
    with contextlib.suppress(OSError, ValueError), open(os.path.join(proc, "meminfo")) as f:
        free += [int(line.split()[1]) * 1024 for line in f if line.startswith("MemAvailable:")]
    with contextlib.suppress(OSError):
        with open(os.path.join(proc, "self", "cgroup")) as f:  # "0::/path" (v2), "4:memory:/path" (v1)
            paths = dict(line.rstrip("\n").split(":", 2)[1:] for line in f if line.count(":") >= 2)
        for root, own, files in ((cgroups, paths.get(""), CGROUP_V2),
                                 (os.path.join(cgroups, "memory"), paths.get("memory"), CGROUP_V1)):  # fmt: skip
            parts = [p for p in (own or "").split("/") if p]  # a limit may sit on any cgroup above ours
            for depth in range(len(parts), -1, -1):  # in a container the mount's root is its own cgroup
                if (left := cgroup_free(os.path.join(root, *parts[:depth]), *files)) is not None:
                    free.append(left)
    return min(free, default=None)


def cgroup_free(folder: str, limit: str, usage: str, cache: str) -> int | None:
    """A memory cgroup's limit less its usage, the page cache it can drop not counted; None: no limit."""

    def read(name):
        with open(os.path.join(folder, name)) as f:
            return f.read()

    try:
        cap = read(limit).strip()
        if cap == "max" or int(cap) >= 2**62:  # v1 writes "no limit" as a huge number
            return None
        stat = dict(line.split() for line in read("memory.stat").splitlines() if line.count(" ") == 1)
        return max(0, int(cap) - int(read(usage)) + int(stat.get(cache, 0)))  # v1's usage is approximate
    except (OSError, ValueError):
        return None


# ---------------------------------------------------------------------------- numerics and the CPU
PORTABLE_V1 = {  # --numerics portable-v1: each library that picks its kernels by CPU held to one choice; each
    # is read when that library is first imported, so these are set before numpy and torch are (`numerics_env`)
    "MKL_CBWR": "AVX2",  # MKL's AVX2 branch on Intel; AMD CPUs run its AUTO branch whatever it says
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own kernels: sums and means, randn, tanh, Adam
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's AVX-512 loops (the envs' sin, cos)
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # oneDNN, behind some of torch's products
}
# --numerics portable-v2 (portable): MKL's strict AVX2 branch on Intel gives AMD's bits for every product of
# an update but the skinny ones, which td3_ant.linear reshapes under it (docs/algorithm.md#reproducibility)
PORTABLE = (
    PORTABLE_V1
    | {
        "MKL_CBWR": "AVX2,STRICT",
        "OPENBLAS_CORETYPE": "Haswell",  # numpy's OpenBLAS (np.linalg.norm in the envs' rewards) at its AVX2 kernels
    }
)
NUMERICS_SETS = {"portable-v2": PORTABLE, "portable-v1": PORTABLE_V1, "native": {}}
NUMBER_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16")  # the CPU flags that change numbers


def numerics_named(name: str) -> str:
    """--numerics as recorded: "portable" is the current portable set, portable-v2."""
    return "portable-v2" if name == "portable" else name


def numerics_of(environ) -> str:
    """The portable set whose every variable `environ` holds, native if it sets none of them, else mixed."""
    for name, held in NUMERICS_SETS.items():
        others = [k for k in PORTABLE if k not in held and k in environ]
        if held and all(environ.get(k) == v for k, v in held.items()) and not others:
            return name
    return "native" if not any(k in environ for k in PORTABLE) else "mixed"


def numerics_of_config(config: dict) -> str:
    """A recorded config's numerics: a record without one ran each library's own kernels (native), and a
    record saying "portable" ran portable-v1 (runs record portable-v2 by name)."""
    numerics = config.get("numerics", "native")
    return "portable-v1" if numerics == "portable" else numerics


def numerics_env(numerics: str, environ) -> dict:
    """`environ` with the variables of the numerics set (portable-v1/v2) or without them all (native)."""
    env = {k: v for k, v in environ.items() if k not in PORTABLE}
    return env | NUMERICS_SETS[numerics_named(numerics)]


def cpu_info(path: str = "/proc/cpuinfo") -> dict:
    """The first processor's fields of /proc/cpuinfo; {} where there is none."""
    info = {}
    with contextlib.suppress(OSError), open(path) as f:
        for line in f:
            if not line.strip():
                break
            if ":" in line:
                key, value = map(str.strip, line.split(":", 1))
                info[key] = value
    return info


def cpu_fields(info: dict | None = None) -> dict:
    """The CPU as run records hold it (this one's, or `cpu_info`'s facts): vendor, model name, family, model,
    stepping, the NUMBER_FLAGS it has, the machine, and the instructions torch's own kernels use here.
    Virtual machines often name only the vendor's line: the ids are then None."""
    import torch

    info = cpu_info() if info is None else info
    number = lambda key: int(info[key]) if info.get(key, "").isdigit() else None
    return {
        "vendor": info.get("vendor_id", "unknown"), "model_name": info.get("model name", "unknown"),
        "family": number("cpu family"), "model": number("model"), "stepping": number("stepping"),
        "flags": [f for f in NUMBER_FLAGS if f in info.get("flags", "").split()],
        "machine": platform.machine() or "unknown", "torch_capability": torch.backends.cpu.get_cpu_capability(),
    }  # fmt: skip


def cpu_label(cpu: dict, short: bool = False) -> str:
    """The one description of a CPU (run records' fields): "AMD EPYC (AuthenticAMD family 26 model 2
    stepping 1, avx2 fma avx512f)"; short, for tables: "AMD EPYC family 26 model 2 (AVX512)", with the
    instructions torch used."""
    known = cpu.get("family") is not None
    if short:
        name = cpu["model_name"] + (f" family {cpu['family']} model {cpu['model']}" if known else "")
        return f"{name} ({cpu['torch_capability']})" if cpu.get("torch_capability") else name
    if not known and not cpu.get("flags") and cpu.get("vendor", "unknown") == "unknown":
        return f"{cpu['model_name']} (model unknown)"  # a record's prose that named no more
    ids = (
        f"family {cpu['family']} model {cpu['model']} stepping {cpu['stepping']}"
        if known
        else "model unknown"
    )
    flags = " ".join(cpu.get("flags", [])) or "none of " + "/".join(NUMBER_FLAGS)
    return f"{cpu['model_name']} ({cpu.get('vendor', 'unknown')} {ids}, {flags})"


def cpu_line(cpu: dict) -> str:
    """The log's line on the CPU: the CPU exactly, torch's CPU capability, and whether bfloat16 products are native."""
    native = sorted({"avx512_bf16", "amx_bf16"} & set(cpu["flags"]))
    bf16 = f"bf16 native ({', '.join(native)})" if native else "bf16 emulated (--precision bf16 is slower)"
    return f"{cpu_label(cpu)}; torch CPU capability {cpu['torch_capability']}; {bf16}"


def outside_guarantee(cpu: dict, numerics: str = "portable-v2") -> str:
    """Why portable numerics promise nothing on this CPU (`cpu_fields`; "" if they do): both sets need
    x86-64, AVX2 and FMA; portable-v2 holds on Intel and AMD CPUs, portable-v1 between AMD CPUs only."""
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


def library_fields() -> dict:
    """torch, the MKL inside it, numpy and the C library: their kernels are part of what a log holds."""
    import numpy
    import torch

    mkl = re.search(r"Math Kernel Library Version ([\d.]+)", torch.__config__.show())
    libc = " ".join(platform.libc_ver()).strip() or "unknown libc"
    return {
        "torch": str(torch.__version__),
        "mkl": mkl[1] if mkl else "none",
        "numpy": numpy.__version__,
        "libc": libc,
    }


def library_label(libraries: dict) -> str:
    """ "torch 2.13.0+cpu, MKL 2024.2, numpy 2.4.6, glibc 2.36" of `library_fields` (a derived record may
    know the torch version alone: what it holds)."""
    names = {"torch": "torch ", "mkl": "MKL ", "numpy": "numpy ", "libc": ""}
    return ", ".join(names[k] + libraries[k] for k in names if k in libraries)


def openblas_core() -> str:
    """The kernels numpy's OpenBLAS picked for this CPU (OPENBLAS_CORETYPE holds them), "unknown" if not found."""
    import glob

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


def numerics_note(numerics: str) -> str:
    """The log's line on the numerics: the set and what it holds, the libraries, and, for portable on a CPU
    it promises nothing for, why."""
    if held := NUMERICS_SETS.get(numerics):
        variables = " ".join(f"{k}={v.replace(' ', ',')}" for k, v in held.items())
        products = "; products of one row or output by torch's kernels, others under 16 padded to 16"
        note = f"{numerics} ({variables}{products if numerics == 'portable-v2' else ''})"
        if outside := outside_guarantee(cpu_fields(), numerics):
            note += f"; outside its guarantee on {outside}"
    elif numerics == "mixed":
        note = "mixed (some of the portable variables set, not all: no guarantee)"
    else:
        note = "native (each library's own kernels for this CPU)"
    return f"{note}; {library_label(library_fields())}; numpy's OpenBLAS core {openblas_core()}"


def restart_with_numerics(loaded: str, numerics: str, command_line: bool) -> None:
    """numpy and torch read the numerics' variables when they load (`loaded`: what they read here): a command
    whose process loaded others starts again with them set (its evaluation worker inherits them)."""
    if loaded == numerics_named(numerics):
        return
    if command_line:
        sys.stdout.flush()
        os.execve(sys.executable, sys.orig_argv, numerics_env(numerics, os.environ))
    raise UsageError(
        f"--numerics {numerics}: numpy and torch were loaded with {loaded} numerics here; run td3_ant.py "
        "as a command (it sets them), or set plumbing.NUMERICS_SETS' variables before they load"
    )


def machine_facts(script: str) -> dict:
    """What a run's numbers depend on besides its config and thread count: the CPU, the libraries, the script."""
    return {"cpu": cpu_fields(), "libraries": library_fields(), "script_sha256": sha256_of(script)}


def changed_facts(was: dict, now: dict) -> str:
    """The facts of `now` that differ from `was` (a checkpoint's), as "key 'was' -> 'now'"; "" if none.
    A fact the checkpoint does not hold is 'not recorded'."""
    said = lambda k, v: cpu_label(v) if k == "cpu" else library_label(v) if k == "libraries" else v
    return ", ".join(  # compared as said: a stretch read from a record's prose is the same CPU as its fields
        f"{k} {said(k, was[k]) if k in was else 'not recorded'!r} -> {said(k, v)!r}"
        for k, v in now.items()
        if k not in was or said(k, was[k]) != said(k, v)
    )


def parse_number(text: str, whole: bool):
    """argparse's type for a finite number; a whole one for counts, in the paper's notation too (5e5, 100)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or (whole and value != int(value)):
        raise argparse.ArgumentTypeError(f"not a {'whole' if whole else 'finite'} number: {text!r}")
    return int(value) if whole else value


def atomic_write(path: str, write) -> None:
    """`write(file)` into a temp file beside `path`, fsync, rename: a kill leaves the old file or the new,
    never half. A refused write (a full disk) is an OSError naming `path`."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fd = os.open(folder, os.O_RDONLY)  # the rename itself reaches the disk
        os.fsync(fd)
        os.close(fd)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror or str(e), path) from None
        raise


def saved_by(save, obj):
    """A writer for atomic_write of what torch.save makes of `obj`, made in memory first: a full disk is
    then the OSError of a plain write, not a failure deep in torch's zip writer."""
    buf = io.BytesIO()
    save(obj, buf)
    return lambda f: f.write(buf.getvalue())


def write_failure(e: OSError, resume: str | None) -> str:
    """A refused write as one line: the file, the cause, and what to do (writes are atomic: the last
    checkpoint is whole). `resume`: the command that continues the run; None before its first checkpoint."""
    where = f"cannot write {e.filename}" if e.filename else "cannot write"
    then = f"continue with: {resume}" if resume else "start the run again (it has no checkpoint yet)"
    if e.errno == errno.ENOSPC:
        return f"{where}: no space left on device; free space there, then {then}"
    return f"{where} ({e.strerror or error_line(e)}); " + (
        f"the last checkpoint is kept: {resume}" if resume else then
    )


def load_file(path: str):
    """A torch file, read without running any code (weights_only). Raises ValueError naming the file."""
    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, corrupted, not a torch file, or a pickle that would call code
        if isinstance(e, pickle.UnpicklingError) and "GLOBAL" in str(e):
            raise ValueError(f"{path} is not a weights-only file (loading it would run code)") from None
        raise ValueError(f"cannot read {path} ({error_line(e)[:160]})") from None


def load_tensors(path: str, shapes: dict):
    """`load_file` of a dict of tensors that must have exactly these names and shapes (ValueError if not)."""
    tensors = load_file(path)
    if not isinstance(tensors, dict) or set(tensors) != set(shapes):
        raise ValueError(f"{path} does not hold this network's parameters")
    for k, shape in ((k, tuple(v.shape)) for k, v in tensors.items() if tuple(v.shape) != tuple(shapes[k])):
        raise ValueError(f"{path}: {k} has shape {shape}, this env needs {shapes[k]}")
    return tensors


RESULT_FILES = (".csv", "_train.csv", ".npy", ".log", ".json")


class RunPaths:
    """The files of one run (`cfg`'s policy, env, seed) under --out, laid out as the TD3 author's reference does."""

    def __init__(self, cfg):
        name, under = f"{cfg.policy}_{cfg.env}_{cfg.seed}", lambda *parts: os.path.join(cfg.out, *parts)
        self.name, self.model_prefix, self.tensorboard = name, under("models", name), under("tensorboard", name)  # fmt: skip
        self.csv, self.train_csv, self.npy, self.log, self.record = (
            under("results", name + x) for x in RESULT_FILES
        )
        self.ckpt_dir, self.lock = under("checkpoints", name), under(f".td3_ant-{name}.lock")
        self.state, self.chunks = under("checkpoints", name, "state.pt"), under("checkpoints", name, "buffer")

    def chunk(self, start: int, stop: int) -> str:
        return os.path.join(self.chunks, f"{start:012d}-{stop:012d}.npy")

    def existing(self) -> list[str]:
        """A checkpoint or results make a run (a log alone: killed before its first checkpoint)."""
        return [p for p in (self.state, self.csv) if os.path.exists(p)]


_held_locks = []  # open lock files, held until release_locks(): for a command, until the process exits


def hold_lock(path: str) -> str | None:
    """An exclusive flock on `path`, holding this pid, kept until release_locks() or the process's end (a
    SIGKILL releases it too); if another process holds it, that one's pid instead."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        return owner
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _held_locks.append(fd)
    return None


def release_locks() -> None:
    while _held_locks:
        os.close(_held_locks.pop())


EVALUATION_COLUMNS = {"timesteps": int, "avg_reward": float, "wall_seconds": float}  # a run's CSV
TRAIN_COLUMNS = {
    "timesteps": int,
    "critic_loss": float,
    "actor_loss": float,
    "q_mean": float,
    "steps_per_s": float,
}


def read_csvs(results_prefix: str) -> tuple[list[dict], list[dict]]:
    """The one reader of a run's CSVs: its evaluations (<prefix>.csv) and its training rows per interval
    (_train.csv; missing: none), each cell as its column's type, an empty one None (no update in it).
    An OSError if the evaluations CSV is missing, a ValueError if it is not one td3_ant.py wrote."""
    tables = []
    for suffix, columns in ((".csv", EVALUATION_COLUMNS), ("_train.csv", TRAIN_COLUMNS)):
        if suffix == "_train.csv" and not os.path.exists(results_prefix + suffix):
            tables.append([])
            continue
        with open(results_prefix + suffix) as f:
            header, *lines = f.read().splitlines()
        if header.split(",") != list(columns):
            raise ValueError(
                f"{results_prefix}{suffix} has the columns {header!r}, not {','.join(columns)!r}"
            )
        kinds = list(columns.items())
        tables.append(
            [{k: kind(x) if x else None for (k, kind), x in zip(kinds, s.split(","))} for s in lines]
        )
    return tables[0], tables[1]


CPU_PROSE = re.compile(
    r"(.*?)(?: \((\S+) family (\d+) model (\d+) stepping (\d+), ([^)]*)\))?(?:; torch CPU capability (\w+))?(?:;.*)?"
)
LIBRARIES_PROSE = re.compile(r"torch (\S+), MKL (\S+), numpy (\S+), (.*)")


def machine_of_prose(facts: dict) -> dict:
    """A record or checkpoint stretch made before the CPU and libraries were fields (td3_ant-run-v1: the
    log's lines), as fields; the torch version is among the libraries. Fields pass as they are."""
    facts = dict(facts)
    if isinstance(cpu := facts.get("cpu"), str):
        name, vendor, family, model, stepping, flags, capability = CPU_PROSE.fullmatch(cpu).groups()
        ids = dict(family=family, model=model, stepping=stepping)
        facts["cpu"] = {"vendor": vendor or "unknown", "model_name": name} | {
            k: int(v) if v else None for k, v in ids.items()
        }
        facts["cpu"] |= {
            "flags": flags.split() if flags and not flags.startswith("none of") else [],
            "torch_capability": capability,
        }
    if isinstance(libraries := facts.get("libraries"), str) and (
        found := LIBRARIES_PROSE.fullmatch(libraries)
    ):
        facts["libraries"] = dict(zip(("torch", "mkl", "numpy", "libc"), found.groups()))
    facts.pop("torch", None)
    return facts


def read_record(results_prefix: str) -> dict | None:
    """The run record <results_prefix>.json: what the tools read of a run (its log is for people). Every
    committed run has one; those made before td3_ant.py wrote them were derived from their CSVs and logs
    (benchmarks/derive_records.py, marked `derived`). None if there is none or it is unreadable."""
    try:
        with open(results_prefix + ".json") as f:
            record = machine_of_prose(json.load(f))
        return record | {"machines": [machine_of_prose(m) for m in record.get("machines", [])]}
    except (OSError, ValueError, AttributeError):  # half a file cannot be (atomic writes): none, or not ours
        return None


# ---------------------------------------------------------------------------- an evaluation worker
STOPS = {signal.SIGINT, signal.SIGTERM}


def _worker_main(inbox, outbox, parent: int, job, init) -> None:
    for sig in STOPS:  # Ctrl-C reaches the group: the parent saves, then stops us
        signal.signal(sig, signal.SIG_IGN)  # a stop held blocked since the spawn is dropped here
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOPS)
    _ = (die := killed_with_parent()) and die()  # a SIGKILLed parent ends us at once, mid-evaluation too;
    # the loop's test covers a parent gone before this
    _ = init and init()  # td3_ant.py's: torch as the parent computes, so inline and worker agree
    while os.getppid() == parent and (args := inbox.get()) is not None:
        outbox.put(job(*args))


class Evaluator:
    """Runs evaluations in step order, in a worker process or (--no-async_eval) here: one result each.
    `job(step, args, interrupt)` returns (step, value, None), or (step, None, (one line, traceback)) if it
    failed: then `error` is raised, as when the worker died. `init` runs first in the worker."""

    def __init__(self, job, worker: bool, init=None, error=RuntimeError):
        self.job, self.error, self.waiting, self.proc, self.outbox = job, error, 0, None, queue.Queue()
        if worker:
            ctx = mp.get_context("spawn")  # fork after torch has started threads can deadlock
            self.inbox, self.outbox = ctx.Queue(), ctx.Queue()
            target, args = _worker_main, (self.inbox, self.outbox, os.getpid(), job, init)
            self.proc = ctx.Process(target=target, args=args)
            self.proc.daemon = True
            held = signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)  # the worker starts with them blocked:
            try:  # a Ctrl-C while it imports waits, then _worker_main ignores it (ours is handled after)
                self.proc.start()
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def submit(self, step: int, args: tuple, interrupt=None) -> None:
        """Here (--no-async_eval), `interrupt` is called at each step: a stop ends the evaluation."""
        if self.proc is None:
            self.outbox.put(self.job(step, args, interrupt))
        else:
            self.inbox.put((step, args))
        self.waiting += 1

    def results(self, block: bool = False, interrupt=lambda: None) -> list[tuple[int, float]]:
        """Finished evaluations, in order; with block, wait for at least one, calling `interrupt` first and
        each second meanwhile (it raises to stop waiting). A dead worker raises."""
        out = []
        if block:
            interrupt()
        while self.waiting:
            try:
                out.append(self.outbox.get(timeout=1.0 if block and not out else 0))
                self.waiting -= 1
            except queue.Empty:
                if not block or out:
                    break
                self.check_alive()  # waiting for one and none came: is the worker still there?
                interrupt()
        if self.proc is not None:
            self.check_alive()
        for step, _, failure in out:
            if failure is not None:
                raise self.error(f"the evaluation of step {step} failed: {failure[0]}", failure[1])
        return [(step, avg) for step, avg, _ in out]

    def check_alive(self) -> None:  # one waitpid: cheap enough for every step, busy or idle
        if (code := self.proc.exitcode) is not None:  # it exits only when told to, or orphaned
            how = f"killed by signal {-code} ({signal_name(-code)})" if code < 0 else f"exit {code}"
            raise self.error(f"the evaluation worker process died ({how})")

    def close(self) -> None:
        if self.proc is not None:  # an evaluation still going is dropped (a resume runs it again)
            self.inbox.put(None)
            self.proc.join(timeout=0 if self.waiting else 5)
            self.proc.kill()
            self.inbox.cancel_join_thread()  # a job left in a dead worker's pipe must not block our exit
