#!/usr/bin/env python3
"""A recorded run made again here from scratch, or another run of it, compared with what it logged, line by line.

    python tools/verify.py results/runs/td3_seed0 --until 20000
    python tools/verify.py results/runs/td3_seed0 --until 5000 --emulate EPYC-Rome   # on qemu-user's CPU model
    python tools/verify.py results/runs/td3_seed0 --against /elsewhere/td3_seed0 --until 500000

It reruns td3_ant.py (the repository's) with the run record's config, numerics and --threads, in a temporary
folder, to step N, and compares its episode and evaluation lines and its CSV rows with the run's; --against
compares a run made elsewhere instead, its log as far as both logs go. Exit 0:
identical, 1: they differ (the first difference is printed), 3: the rerun failed, 128 + n: stopped by
signal n (the rerun is killed at once: it is thrown away); bad input: one line on stderr, exit 2.
--append_to results/measurements/verified.csv adds a row for the README's verified block. With --emulate
MODEL the rerun runs under `qemu-x86_64 -cpu MODEL` (Debian's qemu-user), the numerics' variables set
before it starts (a restart would leave the emulator).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import hashlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from records import (
    PORTABLE_V1_COMMIT,
    config_flags,
    cpu_label,
    killed_with_parent,
    library_label,
    outside_guarantee,
    read_csvs,
    read_record,
    signal_name,
    usage_in_one_line,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "td3_ant.py")
sys.path.insert(0, ROOT)
from td3_ant import Config, UsageError, machine_facts, numerics_env, parse_number  # noqa: E402

STOPS = (signal.SIGINT, signal.SIGTERM)
EPISODE_LINE = re.compile(r"Total Timesteps: (\d+) Episode Num: ")
RERUN_SKIPS = (
    "out",
    "resume",
    "load_model",
    "tensorboard",
    "save_model",
)  # where it goes, not what it computes


def sha256_of(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:12]


def run_record(folder: str) -> tuple[str, dict]:
    """(results prefix, record) of the one run under the --out folder `folder`; a UsageError says why not."""
    results = os.path.join(folder, "results")
    if not os.path.isdir(folder):
        raise UsageError(f"{folder} is not a folder")
    names = sorted(f[: -len(".json")] for f in os.listdir(results) if f.endswith(".json")) if os.path.isdir(results) else []  # fmt: skip
    if len(names) != 1:
        found = f"several runs ({', '.join(names)})" if names else "no run record (results/<run>.json)"
        raise UsageError(f"{folder}: {found}; give the --out folder of one recorded run")
    record = read_record(prefix := os.path.join(results, names[0]))
    if record is None or not isinstance(record.get("config"), dict) or "steps" not in record:
        raise UsageError(f"{prefix}.json is not a td3_ant.py run record")
    for missing in (prefix + x for x in (".csv", "_train.csv", ".log") if not os.path.isfile(prefix + x)):
        raise UsageError(f"{folder}: {missing} is missing: nothing to compare with")
    try:
        read_csvs(prefix)
    except ValueError as e:  # not CSVs td3_ant.py wrote
        raise UsageError(f"{folder}: {e}") from None
    if record["config"].get("load_model"):
        raise UsageError(f"{folder}: the run started from --load_model weights, not from scratch")
    return prefix, record


def made_again_here(record: dict, folder: str) -> None:
    """A UsageError where this td3_ant.py cannot make the run again: numerics it no longer has."""
    if record["config"]["numerics"] == "portable-v1":
        raise UsageError(f"{folder} was made with --numerics portable-v1, which this td3_ant.py does not make; "
                         f"the td3_ant.py of commit {PORTABLE_V1_COMMIT} does")  # fmt: skip


def comparable_through(record: dict, until: int, what_run: str) -> None:
    """A UsageError unless the run's CSVs go through step `until`."""
    if record.get("status") == "finished":
        limit, what = record["steps"], f"{what_run}'s {record['steps']} steps"
    else:  # its log is complete up to its last evaluation
        limit = (record.get("last_evaluation") or {}).get("timesteps", 0)
        what = f"{what_run}'s last evaluation, step {limit} (unfinished)"
    if not 0 < until <= limit:
        raise UsageError(f"--until must be 1 to {what}, got {until}")


def rerun_args(config: dict, out: str, until: int) -> list[str]:
    """td3_ant.py's flags for the run of `config` made again under `out`, to step `until`; with fewer random
    steps where `until` comes first (every step through it is the run's: learning would start after it, and
    the config stays valid). Runs before --numerics were native."""
    config = config | {"max_timesteps": until, "start_timesteps": min(until, config["start_timesteps"])}
    known = {f.name for f in dataclasses.fields(Config)} - set(RERUN_SKIPS)  # a record's others: runtime
    return ["--out", out, "--no-save_model", *config_flags({k: v for k, v in config.items() if k in known})]


def comparable_lines(prefix: str, until: int, log_until: int | None = None) -> list[tuple[int, str]]:
    """(step, text) of what a run made again must repeat through step `until`, in the log's order: its
    episode and evaluation lines (through `log_until` if given), then its CSV rows and train CSV rows
    without their times and speeds."""
    log_until = until if log_until is None else log_until
    evaluations, train = read_csvs(prefix)
    evals, trains = ([r for r in rows if r["timesteps"] <= until] for rows in (evaluations, train))
    cell = lambda v: "" if v is None else repr(v)
    lines, averages = [], iter(evals)
    with open(prefix + ".log") as f:
        for text in f.read().splitlines():
            if (episode := EPISODE_LINE.match(text)) and int(episode[1]) <= log_until:
                lines.append((int(episode[1]), text))
            elif text.startswith("Average Reward") and (row := next(averages, None)):
                _ = row["timesteps"] <= log_until and lines.append((row["timesteps"], text))
    lines += [(r["timesteps"], f"csv {r['timesteps']},{cell(r['avg_reward'])}") for r in evals]
    columns = ("timesteps", "critic_loss", "actor_loss", "q_mean")
    return lines + [(r["timesteps"], "train csv " + ",".join(cell(r[c]) for c in columns)) for r in trains]


def first_difference(made: list, again: list, where: str = "here") -> str | None:
    """The first line where `again` (made `where`) is not `made`, both values; None if they are the same."""
    for k in range(max(len(made), len(again))):
        a, b = (x[k] if k < len(x) else (None, "(no line)") for x in (made, again))
        if a != b:
            return f"at step {(a[0] if a[0] is not None else b[0])}: the run has {a[1]!r}, {where} {b[1]!r}"
    return None


def cpus_of(record: dict) -> str:
    """The CPUs that made the run (`read_record`'s fields), each with its first step if several."""
    stretches = record.get("machines") or [{"from_step": 0, "cpu": record.get("cpu")}]
    models = [(m.get("from_step", 0), cpu_label(m["cpu"]) if m.get("cpu") else "unknown") for m in stretches]
    models = [m for k, m in enumerate(models) if k == 0 or m[1] != models[k - 1][1]]
    return models[0][1] if len(models) == 1 else ", ".join(f"{m} from step {s}" for s, m in models)


def why_no_match(record: dict, here_cpu: dict, here_libraries: dict, here_label: str = "") -> str:
    """Why a rerun on `here_cpu` (fields; `here_label` if it is not this machine's) with `here_libraries`
    need not match the run ("" if it should)."""
    numerics, made_on, here = record["config"]["numerics"], cpus_of(record), here_label or cpu_label(here_cpu)
    if numerics == "native" and made_on != here:
        return f"it was made with native numerics on {made_on}, and this CPU is {here}"
    if (made_with := record.get("libraries", here_libraries)) != here_libraries:
        return f"it was made with {library_label(made_with)}, here {library_label(here_libraries)}"
    if numerics != "native" and (outside := outside_guarantee(here_cpu, numerics)):
        return f"it was made with {numerics} numerics, and this is {outside}"
    return ""


def emulated_cpu(model: str) -> tuple[str, dict]:
    """(label, facts as `cpu_fields`' that portable numerics need) of qemu-user's CPU `model`, e.g. "Intel Core Processor (Haswell)
    (emulated: qemu-user 7.2.22, -cpu Haswell)"; a UsageError where qemu-x86_64 or the model is missing."""
    if not shutil.which("qemu-x86_64"):
        raise UsageError("--emulate needs qemu-x86_64 (Debian: apt-get install -y qemu-user)")
    run = lambda *a: subprocess.run(["qemu-x86_64", *a], capture_output=True, text=True).stdout
    rows = [line.split(None, 2)[1:] for line in run("-cpu", "help").splitlines() if line.startswith("x86 ")]
    models = {row[0]: row[1] if len(row) > 1 else row[0] for row in rows}
    if model not in models:
        raise UsageError(f"--emulate {model}: qemu-x86_64 has no such CPU (qemu-x86_64 -cpu help lists them)")
    name = models[model]
    for _ in range(3):  # "(alias of Haswell-v3)", or "(alias configured by machine type)": its -v1
        if alias := re.fullmatch(r"\(alias of (\S+)\)", name):
            name = models.get(alias[1], alias[1])
        elif name.startswith("(alias"):
            name = models.get(f"{model}-v1", model)
    version = re.search(r"version ([\d.]+)", run("--version"))
    vendor = {"Intel": "GenuineIntel", "AMD": "AuthenticAMD"}.get(name.split()[0], "unknown")
    label = f"{name} (emulated: qemu-user {version[1] if version else '?'}, -cpu {model})"
    return label, {"vendor": vendor, "flags": ["avx2", "fma"], "machine": "x86_64"}  # without them it stops


def verify_run(folder: str, until: int, script: str, append_to: str = "", emulate: str = "") -> int:
    """The run under `folder` made again from scratch in a temporary folder, with its
    config, numerics and threads, to step `until`; its lines compared with the run's. 0: identical, 1: not,
    3: the rerun failed (nothing compared), 128 + n: stopped by signal n. Bad input: a UsageError."""
    prefix, record = run_record(folder)
    comparable_through(record, until, "the run")
    made_again_here(record, folder)
    facts, t0 = machine_facts(), time.perf_counter()
    info, libraries = facts["cpu"], facts["libraries"]
    here = cpu_label(info)
    if emulate:  # the rerun runs on the emulated CPU
        here, info = emulated_cpu(emulate)
    config, name = record["config"], os.path.basename(prefix)
    numerics = config["numerics"]
    print(
        f"verify: {name} of {folder}, made on {cpus_of(record)} ({numerics} numerics, --threads {config.get('threads', 1)})"
    )
    print(f"verify: this CPU is {here}; {library_label(libraries)}")
    if why := why_no_match(record, info, libraries, here):
        print(f"verify: no match is expected here: {why}")
    if (made_by := record.get("script_sha256")) and made_by != sha256_of(script):
        print(f"verify: the run was made by td3_ant.py sha256:{made_by}, this is {sha256_of(script)}")
    tmp = tempfile.mkdtemp(prefix="td3_ant-verify-")
    cmd = [sys.executable, script, *rerun_args(config, tmp, until)]
    cmd = ["qemu-x86_64", "-cpu", emulate, *cmd] if emulate else cmd
    stop, child = [], None

    def on_signal(number, _):
        stop.append(number)
        if child is not None:  # None: not started yet; kill() passes over one already reaped
            child.kill()  # its run is thrown away: nothing to finish

    previous = {sig: signal.signal(sig, on_signal) for sig in STOPS}
    try:
        with tempfile.TemporaryFile("w+") as err:  # a file: a full pipe would block the rerun
            env = numerics_env(numerics, os.environ)
            # killed_with_parent: a verify killed outright (SIGKILL, a hang-up) ends its rerun too
            child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, env=env,
                                     preexec_fn=killed_with_parent())  # fmt: skip
            if stop:  # a stop came while it started
                child.kill()
            for text in child.stdout:
                if text.startswith("Progress:"):
                    print("verify: " + text.rstrip(), flush=True)
            code = child.wait()
            err.seek(0)
            error = (err.read().strip().splitlines() or ["no message"])[-1]
        if stop:
            print(f"verify: stopped by {signal_name(stop[0])}; nothing compared")
            return 128 + stop[0]
        if code == 2:
            raise UsageError(f"the rerun refused to start: {error}")
        if code != 0:
            print(f"verify: the rerun failed (exit {code}): {error}; nothing compared")
            return 3
        other = os.path.join(tmp, "results", name)
        said = (cpus_of(record), here, f"this CPU is {here}")
        return compare(prefix, other, until, until, said, (folder, append_to, t0))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # before the handlers go: a Ctrl-C now still cleans up
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def compare(
    prefix: str, other: str, until: int, log_until: int, cpus: tuple, row: tuple, where="here"
) -> int:
    """The run's lines through `until` (its log's through `log_until`) against the other's: 0 identical, 1
    not (the first difference, both values and both CPUs said). `cpus`: (the run's, the other's, how to say
    the other's); `row`: (folder, --append_to, start time)."""
    made, again = (comparable_lines(p, until, log_until) for p in (prefix, other))
    difference = first_difference(made, again, where)
    result = f"identical through step {until} ({len(made)} lines)" if difference is None else "differs"
    if difference is None and log_until < until:
        result = result[:-1] + f"; the logs through step {log_until}, where one ends)"
    print(f"verify: {result}" if difference is None else f"verify: differs {difference}")
    if difference is not None:
        print(f"verify: the run was made on {cpus[0]}; {cpus[2]}")
    folder, append_to, t0 = row
    if append_to:
        append_verified(append_to, cpus[1], folder, until, result, time.perf_counter() - t0)
    return 0 if difference is None else 1


def logged_to(prefix: str) -> int:
    """The last step a run's log reaches (its last episode line)."""
    with open(prefix + ".log") as f:
        steps = [int(m[1]) for m in map(EPISODE_LINE.match, f.read().splitlines()) if m]
    return max(steps, default=0)


def verify_against(folder: str, other: str, until: int, append_to: str = "") -> int:
    """The run under `folder` against another run of the same config under `other` (made elsewhere): the
    same lines compared, the logs as far as both go. 0: identical, 1: not; bad input: a UsageError."""
    t0 = time.perf_counter()
    (prefix, record), (other_prefix, other_record) = run_record(folder), run_record(other)
    for rec, what in ((record, "the run"), (other_record, "the other run")):
        comparable_through(rec, until, what)
    skip = lambda config: {
        k: v for k, v in config.items() if k not in (*RERUN_SKIPS, "threads", "async_eval", "max_timesteps")
    }
    if (a := skip(record["config"])) != (b := skip(other_record["config"])):
        differ = ", ".join(
            f"{k} {a.get(k)!r} / {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)
        )
        raise UsageError(f"{other} is not a run of the same config: {differ}")
    cpus = (cpus_of(record), cpus_of(other_record), f"the other run on {cpus_of(other_record)}")
    print(
        f"verify: {os.path.basename(prefix)} of {folder}, made on {cpus[0]} ({record['config']['numerics']} numerics)"
    )
    print(f"verify: against {other}, made on {cpus[1]}")
    log_until = min(until, logged_to(prefix), logged_to(other_prefix))
    return compare(prefix, other_prefix, until, log_until, cpus, (folder, append_to, t0), "the other")


VERIFIED_COLUMNS = ("date", "cpu", "run", "until", "result", "seconds")


def append_verified(path: str, cpu: str, run: str, until: int, result: str, seconds: float) -> None:
    """A row of results/measurements/verified.csv: where verify.py ran, on what, and what it found."""
    new = not os.path.exists(path)
    with open(path, "a", newline="") as f:
        out = csv.writer(f)
        if new:
            out.writerow(VERIFIED_COLUMNS)
        out.writerow([datetime.date.today().isoformat(), cpu, run, until, result, f"{seconds:.0f}"])


def main(argv: list[str] | None = None) -> int:
    parser = usage_in_one_line(
        argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False), "verify.py"
    )
    parser.add_argument("run", metavar="DIR", help="the --out folder of a recorded run")
    parser.add_argument(
        "--until",
        required=True,
        type=lambda t: parse_number(t, True),
        metavar="N",
        help="compare through this step",
    )
    parser.add_argument(
        "--append_to", default="", metavar="CSV", help="add a row to this (results/measurements/verified.csv)"
    )
    parser.add_argument(
        "--against",
        default="",
        metavar="DIR",
        help="compare with this run of the same config, made elsewhere",
    )
    parser.add_argument(
        "--emulate",
        default="",
        metavar="MODEL",
        help="make it again under qemu-x86_64 -cpu MODEL (qemu-user)",
    )
    args = parser.parse_args(argv)
    try:
        if args.against and args.emulate:
            raise UsageError("--against compares two runs already made: it takes no --emulate")
        if args.against:
            return verify_against(args.run, args.against, args.until, args.append_to)
        return verify_run(args.run, args.until, SCRIPT, args.append_to, args.emulate)
    except UsageError as e:
        sys.stderr.write(f"verify.py: error: {e}\n")
        return 2
    except OSError as e:  # a full disk, an unwritable --append_to: nothing compared or recorded
        sys.stderr.write(f"verify.py: error: cannot read or write {e.filename or ''} ({e.strerror or e})\n")
        return 1


if __name__ == "__main__":
    sys.exit(main())
