#!/usr/bin/env python3
"""The experiment grid in one command: every (env, variant, seed) a td3_ant.py run, as Ray tasks.

    python tools/sweep.py --variants td3 ddpg notwin nosmooth nodelay buffer20k --seeds 0-4
    python tools/sweep.py --variants bf16 --seeds 0-4 --address auto        # on a running Ray cluster
    python tools/sweep.py --variants td3 --seeds 0-1 -- --max_timesteps 2e4  # flags after -- go to every run
    python tools/sweep.py --envs HopperBulletEnv-v0 Walker2DBulletEnv-v0 --seeds 0-2 -- --max_timesteps 1e6

Each run is `td3_ant.py <the variant's flags> <the flags after --> --seed <k> --threads 1 --out
<out>/<variant>_seed<k>`, one Ray task with one CPU; with --envs, each (env, variant, seed) is
`<out>/<env>_<variant>_seed<k>`, run with `--env <env>`, submitted seed by seed (every env's seed 0 first).
Finished runs are skipped, runs with a checkpoint continue with --resume, and a task whose process or node
dies is retried once the old process is gone (td3_ant.py's run lock), resuming from its last checkpoint.
On a cluster the runs write to --out, so every node needs it on a shared filesystem (docs/sweep.md).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import functools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid

from records import killed_with_parent, read_record, signal_name, usage_in_one_line

# td3_ant.py is imported where a run is made, not here: plot_results.py imports VARIANTS without torch
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SCRIPT = os.path.join(ROOT, "td3_ant.py")
sys.path.insert(0, ROOT)

VARIANTS = {  # name -> (td3_ant.py flags, title in the results tables)
    "td3": ([], "TD3 (the paper's setting)"),
    "ddpg": (["--policy", "DDPG"], "DDPG-style (`--policy DDPG`: one critic, no smoothing, no delay)"),
    "notwin": (["--no-twin"], "no twin critic (`--no-twin`)"),
    "nosmooth": (["--policy_noise", "0"], "no target policy smoothing (`--policy_noise 0`)"),
    "nodelay": (["--policy_freq", "1"], "no delayed policy updates (`--policy_freq 1`)"),
    "buffer20k": (["--buffer_size", "20000"], "the paper's STEP 1 replay memory (`--buffer_size 20000`)"),
    "bf16": (["--precision", "bf16"], "TD3 with `--precision bf16`"),
}


# the workers import this file and records.py from tools/, td3_ant.py from the repository's root
RUNTIME_ENV = {"env_vars": {"PYTHONPATH": os.pathsep.join((ROOT, HERE))}}


class UsageError(ValueError):
    """Bad input, refused before anything starts: one line on stderr, exit 2 (td3_ant.py's own refusals
    become one, named by the run)."""


class GridFailed(Exception):
    """Ray failed under the grid: one line on stderr, exit 1; the same command continues it."""


def parse_seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            first, last = (int(x) for x in text.split("-", 1))
        else:
            first = last = int(text)
    except ValueError:
        raise UsageError(f"--seeds: not a seed or a range like 0-4: {text!r}") from None
    if first < 0 or last < first:
        raise UsageError(f"--seeds: {text!r} is an empty or negative range")
    return list(range(first, last + 1))


class Job:
    """One run of the grid, (env, variant, seed): its command line and what its folder holds."""

    def __init__(self, variant: str, seed: int, out: str, extra: list[str], env: str | None = None):
        import td3_ant

        self.variant, self.seed, self.name = variant, seed, f"{env + '_' if env else ''}{variant}_seed{seed}"
        self.out = os.path.join(out, self.name)
        self.flags = [*VARIANTS[variant][0], *extra, "--seed", str(seed), "--threads", "1", "--out", self.out]
        self.flags += ["--env", env] if env else []
        try:
            cfg, _ = td3_ant.config_from_args(self.flags)  # td3_ant.py's own checks of a config
            td3_ant.check_machine(cfg)
            refusal = None
        except td3_ant.UsageError as e:
            refusal = str(e)
        except SystemExit:  # argparse said it on stderr
            refusal = "see the line above"
        if refusal:
            raise UsageError(f"{self.name}: td3_ant.py refuses {' '.join(extra) or 'the flags'}: {refusal}")
        self.paths, self.target = td3_ant.RunPaths(cfg), cfg.max_timesteps

    def record(self) -> dict:
        """The run's record (td3_ant.py writes it at every checkpoint); empty if the run has none."""
        return read_record(self.paths.record.removesuffix(".json")) or {}

    def steps_done(self) -> int:
        """Steps evaluated."""
        return (self.record().get("last_evaluation") or {}).get("timesteps", 0)

    def state(self) -> str:
        record = self.record()
        if record.get("status") == "finished" and record["steps"] >= self.target:
            return "finished"
        if os.path.exists(self.paths.checkpoint):
            return "resume"
        return "conflict" if os.path.exists(self.paths.csv) else "new"  # as td3_ant.py decides

    def progress(self) -> str:
        """The run's name, steps, last evaluation, steps/s and ETA, from its record."""
        record = self.record()
        steps, rate = record.get("steps", 0), record.get("steps_per_s")
        last = record.get("last_evaluation")
        avg = f"{last['avg_reward']:.6f}" if last else "-"
        speed = f"{rate:.0f} steps/s" if rate else "- steps/s"
        speed += f" | {eta(self.target - steps, rate)}"
        return f"{self.name:>20}: {steps:>7}/{self.target} steps | last evaluation {avg} | {speed}"


def run_task(flags: list[str], lock: str, stop_file: str, script: str, sweep_id: str) -> int:
    """In a Ray worker: note this attempt in the run's folder (the driver names retries from it), wait
    until no process holds the run (a retry follows a lost worker only once its td3_ant.py is gone), then
    run it, resuming when it has a checkpoint; when `stop_file` appears (the sweep was stopped), SIGTERM
    it: it stops at its next step (its last checkpoint kept), and a run not started yet is not started. Returns td3_ant.py's exit
    status; raises RunDied (retried) if its process died, RunRefused (not retried) if it refused the run
    or diverged (exit 2 or 3: a retry would do the same)."""
    import ray

    if os.path.exists(stop_file):  # the sweep was stopped before this task started
        return 0
    out, attempt = flags[flags.index("--out") + 1], uuid.uuid4().hex[:12]
    os.makedirs(out, exist_ok=True)
    node = ray.get_runtime_context().get_node_id()
    note_attempt(out, sweep_id, attempt=attempt, node=node, ip=ray.util.get_node_ip_address())
    if not wait_for_lock(lock, stop_file):
        return 0
    import td3_ant

    cfg, _ = td3_ant.config_from_args(flags)
    resume = ["--resume"] if os.path.exists(td3_ant.RunPaths(cfg).checkpoint) else []
    with tempfile.TemporaryFile() as err:
        # SIGKILL when this Ray worker dies (its node or driver lost): the run ends at once and frees its lock
        # for the retry, which resumes from the last checkpoint, bit for bit
        proc = subprocess.Popen([sys.executable, script, *flags, *resume], stdout=subprocess.DEVNULL,
                                stderr=err, preexec_fn=killed_with_parent())  # fmt: skip
        code, stopped = None, False
        try:
            while code is None:
                try:
                    code = proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    if os.path.exists(stop_file):
                        proc.send_signal(signal.SIGTERM)
                        code, stopped = proc.wait(), True
        except KeyboardInterrupt:  # ray.cancel of this task: the run stops as the stop file stops it
            proc.send_signal(signal.SIGTERM)
            proc.wait()
            raise
        err.seek(0)
        said = (err.read().decode(errors="replace").strip().splitlines() or [""])[-1][:300]
    if code == 0 or (stopped and code in (130, 143)):
        return code
    note_attempt(out, sweep_id, attempt=attempt, exit=code)
    raise (RunRefused if code in (2, 3) else RunDied)(f"td3_ant.py exited {code} in {out}: {said}")


def wait_for_lock(lock: str, stop_file: str) -> bool:
    """Wait while a td3_ant.py of this run is alive (it holds the lock); False if the sweep is stopped."""
    while not os.path.exists(stop_file):
        if lock_is_free(lock):
            return True
        time.sleep(1.0)
    return False


def lock_is_free(lock: str) -> bool:
    """Whether no process holds td3_ant.py's flock on the run: taken and let go at once (td3_ant.py takes
    it itself), the pid it holds left as it is."""
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)  # releases the flock


ATTEMPTS = ".sweep-attempts"  # in a run's folder: one JSON line per task attempt and per process death


def note_attempt(out: str, sweep_id: str, **fields) -> None:
    with open(os.path.join(out, ATTEMPTS), "a") as f:
        f.write(json.dumps({"sweep": sweep_id, **fields}) + "\n")


def read_attempts(out: str, sweep_id: str) -> list[dict]:
    """This sweep's attempts at one run, in order, each with the exit code its td3_ant.py died with."""
    attempts = []
    with contextlib.suppress(OSError), open(os.path.join(out, ATTEMPTS)) as f:
        for line in f:
            with contextlib.suppress(ValueError):
                record = json.loads(line)
                if record.get("sweep") != sweep_id:
                    continue
                if "node" in record:
                    attempts.append(record)
                else:  # an exit: of the attempt it names (another may have started meanwhile)
                    for a in reversed(attempts):
                        if a.get("attempt") == record.get("attempt"):
                            a["exit"] = record.get("exit")
                            break
    return attempts


def retry_reason(previous: dict, alive: set) -> str:
    node = f"{previous['ip']} ({previous['node'][:8]})"
    if previous["node"] not in alive:  # the root cause, though its td3_ant.py may have died of it first
        return f"its node {node} was lost"
    if previous.get("exit") is not None:
        code = previous["exit"]
        how = f"killed by {signal_name(-code)}" if code < 0 else f"exit {code}"
        return f"its td3_ant.py on node {node} died ({how})"
    return f"its Ray worker on node {node} died"


class RunDied(Exception):
    """A run's process died (killed, out of memory): the task is retried and resumes."""


class RunRefused(Exception):
    """td3_ant.py refused the run (exit 2) or it diverged (exit 3): a retry would do the same."""


def check_env(env_id: str) -> None:
    """An env td3_ant.py can run (registered, Box actions), made once here: refused before anything starts."""
    import td3_ant

    try:
        with td3_ant.c_output_silenced(1):
            td3_ant.make_env(env_id).close()
    except td3_ant.UsageError as e:
        raise UsageError(f"--envs: {e}") from None


def reachable(address: str) -> None:
    """Ray retries an unreachable head for minutes: try its port first."""
    import socket

    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except (OSError, ValueError) as e:
        raise UsageError(f"--address {address}: cannot reach a Ray head there ({e})") from None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", default=None, help="gymnasium ids (default: td3_ant.py's Ant)")
    parser.add_argument("--variants", nargs="+", default=["td3"], help=f"of {', '.join(VARIANTS)}")
    parser.add_argument("--seeds", default="0", help="a seed or a range, e.g. 0-4")
    parser.add_argument("--out", default="results/runs", help="folder of the run folders")
    parser.add_argument(
        "--address", default="", help="a Ray cluster: auto or HOST:PORT (default: a local Ray)"
    )
    parser.add_argument("--num_cpus", type=int, default=os.cpu_count(), help="CPUs of the local Ray")
    parser.add_argument(
        "--script", default=SCRIPT, help="the td3_ant.py to run (default: the repository's, above tools/)"
    )
    usage_in_one_line(parser, "sweep.py")
    args = parser.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    try:
        unknown = [v for v in args.variants if v not in VARIANTS]
        if unknown:
            raise UsageError(f"unknown variant {unknown[0]!r}; known: {', '.join(VARIANTS)}")
        if args.num_cpus < 1:
            raise UsageError(f"--num_cpus must be positive, got {args.num_cpus}")
        for flag in ("--env", "--seed", "--threads", "--out", "--resume"):  # the sweep sets them per run
            if (flag != "--env" or args.envs) and any(x == flag or x.startswith(flag + "=") for x in extra):
                better = {"--env": "--envs", "--seed": "--seeds", "--out": "--out before --"}.get(flag, "")
                raise UsageError(
                    f"{flag} after -- is set by the sweep for each run" + (better and f"; use {better}")
                )
        for env in args.envs or []:
            check_env(env)
        seeds, envs = parse_seeds(args.seeds), list(dict.fromkeys(args.envs or [None]))
        args.variants = list(dict.fromkeys(args.variants))  # one task per run
        jobs = [Job(v, s, args.out, extra, env) for s in seeds for env in envs for v in args.variants]
        if args.address and args.address != "auto":
            reachable(args.address)
        return sweep(jobs, args, argv)
    except (UsageError, GridFailed) as e:
        sys.stderr.write(f"sweep.py: error: {e}\n")
        return 2 if isinstance(e, UsageError) else 1


def sweep(jobs: list[Job], args, argv: list[str]) -> int:
    todo = []
    for job in jobs:
        state = job.state()
        if state == "finished":
            print(f"{job.name}: finished ({job.steps_done()} steps), skipped")
        elif state == "conflict":
            print(
                f"{job.name}: results without a checkpoint under {job.out}: left as it is (not overwritten)"
            )
        else:
            print(f"{job.name}: {'continues from its checkpoint' if state == 'resume' else 'starts'}")
            todo.append(job)
    if todo:
        code = launch(todo, args, argv)
        if code:
            return code
    if os.path.isdir(args.out):  # the tables and figures go beside the runs' folder
        where = os.path.dirname(os.path.abspath(args.out))
        ours = where == os.path.join(ROOT, "results")  # this checkout's results/: its docs are rewritten too
        docs = [os.path.join(ROOT, "docs", "results.md"), os.path.join(ROOT, "README.md")] if ours else []
        plot = [sys.executable, os.path.join(HERE, "plot_results.py"), "--runs", args.out, "--out", where]
        plot += ["--readme", docs[0] if ours else "none", "--readme_main", docs[1] if ours else "none"]
        subprocess.run(plot, stdout=subprocess.DEVNULL, check=False)
        shown = "".join(f" and {d}" for d in docs)
        print(f"tables: {where}/summary.md{shown}; figures: {where}/*.png")
    return 0


@contextlib.contextmanager
def fds_redirected(target: int, fds: tuple[int, ...]):
    """Meanwhile, what this process (its C libraries included) writes on `fds` goes to the fd `target`."""
    sys.stdout.flush(), sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    for fd in fds:
        os.dup2(target, fd)
    try:
        yield
    finally:
        sys.stdout.flush(), sys.stderr.flush()
        for fd, copy in zip(fds, saved):
            os.dup2(copy, fd)
            os.close(copy)


@contextlib.contextmanager
def ray_output_to(fd: int):
    """Ray writes on fds 1 and 2 (its C++ logs) and prints through sys.stdout (the raylet's task and node
    messages): meanwhile all of it goes to `fd`. Yields the real stdout, for the sweep's own lines."""
    with os.fdopen(os.dup(1), "w", buffering=1) as mine, fds_redirected(fd, (1, 2)):
        yield mine


def auth_token_here() -> bool:
    """Whether this process has a Ray token: RAY_AUTH_TOKEN, RAY_AUTH_TOKEN_PATH's file, ~/.ray/auth_token."""
    path = os.environ.get("RAY_AUTH_TOKEN_PATH") or os.path.expanduser("~/.ray/auth_token")
    return bool(os.environ.get("RAY_AUTH_TOKEN")) or os.path.isfile(path)


def start_ray(args) -> None:
    """A new local Ray of --num_cpus (whatever RAY_ADDRESS or a head's leftover ray_current_cluster file
    say), or the cluster at --address with Ray's token authentication. Ray's messages go to <out>/.sweep-ray.log."""
    if args.address and "RAY_AUTH_MODE" not in os.environ and auth_token_here():
        os.environ["RAY_AUTH_MODE"] = "token"  # as `ray start` does; Ray reads it once, at import
    import ray

    from td3_ant import error_line

    where = args.address or "local"
    common = dict(runtime_env=RUNTIME_ENV, log_to_driver=False, configure_logging=False)
    with tempfile.TemporaryFile() as said, ray_output_to(said.fileno()):
        try:
            if args.address:
                ray.init(address=args.address, **common)
            else:
                ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False, **common)
        except Exception as e:  # an unreachable address, a missing or wrong token, ...
            said.seek(0)
            if "token" in str(e).lower() or b"InvalidAuthToken" in said.read():
                raise UsageError(
                    f"--address {where}: the cluster refused this driver's authentication token; set "
                    "RAY_AUTH_TOKEN to the head's token, or RAY_AUTH_TOKEN_PATH to a copy of its ~/.ray/auth_token"
                ) from None
            raise UsageError(f"--address {where}: Ray did not start ({error_line(e)})") from None
        said.seek(0)
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, RAY_LOG), "ab") as f:
            f.write(said.read())


RAY_LOG = ".sweep-ray.log"  # in --out: what Ray itself prints (worker and node failures, warnings)


def launch(todo: list[Job], args, argv: list[str]) -> int:
    from td3_ant import error_line

    start_ray(args)
    with open(os.path.join(args.out, RAY_LOG), "ab") as ray_log, ray_output_to(ray_log.fileno()) as show:
        try:
            return watch_grid(todo, args, argv, show)
        except Exception as e:  # Ray itself failed (its head lost, ...): every run's checkpoint stays
            failure = error_line(e)
    raise GridFailed(
        f"Ray failed ({failure}); the same command continues the grid (Ray's log: {ray_log.name})"
    )


def watch_grid(todo: list[Job], args, argv: list[str], show) -> int:
    """Submit the runs, show their progress, name each retry, stop them all on SIGINT/SIGTERM."""
    import ray

    from td3_ant import hms

    task = ray.remote(num_cpus=1, max_retries=3, retry_exceptions=[RunDied])(run_task)
    stop_file = os.path.join(args.out, ".sweep-stop")  # on the shared --out: every node's tasks see it
    with contextlib.suppress(FileNotFoundError):
        os.unlink(stop_file)
    sweep_id, script = f"{os.getpid()}-{time.time_ns()}", os.path.abspath(args.script)
    refs = {task.remote(job.flags, job.paths.lock, stop_file, script, sweep_id): job for job in todo}
    stop = []
    previous = {
        s: signal.signal(s, lambda signum, _: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)
    }
    start, pending, tty = time.monotonic(), list(refs), show.isatty()
    before = sum(min(job.steps_done(), job.target) for job in todo)  # steps done before this sweep
    shown, next_print, retries = 0, start, Retries(todo, sweep_id)
    try:
        while pending and not stop:
            _, pending = ray.wait(pending, timeout=2.0, num_returns=len(pending))
            retried = retries.lines()
            lines = [job.progress() for job in todo] + [grid_eta(todo, start, before)]
            if tty:
                show.write(("\x1b[F" * shown) + "".join(line + "\x1b[K\n" for line in retried + lines))
                shown = len(lines)
            else:
                print("\n".join(retried), end="\n" if retried else "", file=show)
                if time.monotonic() >= next_print:  # not a terminal: plain lines, once a minute
                    print("\n".join(lines), file=show)
                    next_print += 60
            show.flush()
        if stop:
            stop_grid(pending, refs, stop_file, sweep_id)
            print(
                f"stopped: a run goes on from its last checkpoint. Continue with: python tools/sweep.py {' '.join(argv)}",
                file=show,
            )
            return 128 + stop[0]
        failed = []
        for ref, job in refs.items():
            try:
                ray.get(ref)
            except Exception as e:
                failed.append(f"{job.name}: {str(e).strip().splitlines()[-1][:200]}")
        deadline = time.monotonic() + Retries.HOLD
        while retries.held() and time.monotonic() < deadline:  # a lost node's retry, not yet explained
            time.sleep(1.0)
            for line in retries.lines():
                print(line, file=show)
        for line in retries.lines(final=True) + [f"failed after retries: {x}" for x in failed]:
            print(line, file=show)
        print(f"grid done in {hms(time.monotonic() - start)}", file=show)
        return 1 if failed else 0
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        ray.shutdown()


def stop_grid(pending: list, refs: dict, stop_file: str, sweep_id: str) -> None:
    """The stop file tells each running run to stop (it goes on from its last checkpoint); wait for them. A task waiting in Ray's
    queue for a CPU (on a cluster that other work fills) would wait for one: it is cancelled, whether it
    never ran or is the retry of an attempt that ended (its td3_ant.py died, or its node was lost). A task
    checks the stop file after noting its attempt (wait_for_lock) and the attempts are read after the stop
    file exists, so a task cancelled here has not started td3_ant.py (were it running, run_task would
    SIGTERM it on the cancel). A retry after a Ray worker died on a live node looks like a running attempt:
    it is waited for."""
    import ray

    open(stop_file, "w").close()
    cancelled = set()
    while pending:
        alive = functools.cache(lambda: {n["NodeID"] for n in ray.nodes() if n["Alive"]})  # asked if needed
        for ref in pending:
            if ref not in cancelled and waits_in_queue(read_attempts(refs[ref].out, sweep_id), alive):
                ray.cancel(ref)
                cancelled.add(ref)
        _, pending = ray.wait(pending, timeout=1.0, num_returns=len(pending))
    os.unlink(stop_file)


def waits_in_queue(attempts: list[dict], alive) -> bool:
    """Whether a pending task runs no td3_ant.py: it never started, or its last attempt ended (its
    td3_ant.py died, or its node is not in alive(), the set of live nodes): a retry, queued or starting."""
    if not attempts:
        return True
    return attempts[-1].get("exit") is not None or attempts[-1]["node"] not in alive()


class Retries:
    """Names each retry of a run in one line: which run, where, and why. A lost node is first seen as its
    Ray worker's death; a cause that unclear is held until Ray has marked the node dead, or HOLD seconds."""

    HOLD = 30.0

    def __init__(self, todo: list[Job], sweep_id: str):
        self.todo, self.sweep_id = todo, sweep_id
        self.told = {job.name: 1 for job in todo}  # attempts accounted for, per run (the first is no retry)
        self.first_seen: dict[tuple, float] = {}

    def lines(self, final: bool = False) -> list[str]:
        import ray

        out, alive, now = [], None, time.monotonic()
        for job in self.todo:
            attempts = read_attempts(job.out, self.sweep_id)
            for k in range(self.told[job.name], len(attempts)):
                alive = alive or {n["NodeID"] for n in ray.nodes() if n["Alive"]}
                why = retry_reason(attempts[k - 1], alive)
                seen = self.first_seen.setdefault((job.name, k), now)
                if "Ray worker" in why and now - seen < self.HOLD and not final:
                    break  # perhaps its node is being lost: ask again at the next poll
                out.append(
                    f"{job.name}: retried on node {attempts[k]['ip']} ({attempts[k]['node'][:8]}): {why}"
                )
                self.told[job.name] = k + 1
        return out

    def held(self) -> bool:
        return any(len(read_attempts(job.out, self.sweep_id)) > self.told[job.name] for job in self.todo)


def eta(remaining: float, rate: float | None) -> str:
    """ "ETA h:mm:ss" for `remaining` steps at `rate` per second, "ETA ?" without a rate."""
    from td3_ant import hms

    return f"ETA {hms(remaining / rate)}" if rate else "ETA ?"


def grid_eta(todo: list[Job], start: float, before: int) -> str:
    from td3_ant import hms

    done = sum(min(job.steps_done(), job.target) for job in todo)
    total = sum(job.target for job in todo)
    elapsed = time.monotonic() - start
    rate = (done - before) / elapsed if done > before and elapsed > 0 else None
    return f"grid: {done}/{total} evaluated steps | elapsed {hms(elapsed)} | {eta(total - done, rate)}"


if __name__ == "__main__":
    sys.exit(main())
