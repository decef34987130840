"""Shared helpers: run td3_ant.py as a user does (a subprocess), read what it wrote, tiny envs."""

import ast
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "td3_ant.py")
TOOLS = os.path.join(ROOT, "tools")
sys.path[:0] = [ROOT, TOOLS, os.path.join(TOOLS, "benchmarks")]


def portable_variables() -> dict:
    """td3_ant.PORTABLE, read from its source: importing td3_ant would load numpy and torch first."""
    with open(SCRIPT) as f:
        found = (
            n for n in ast.parse(f.read()).body if isinstance(n, ast.Assign) and n.targets[0].id == "PORTABLE"
        )
    return ast.literal_eval(next(found).value)


# numpy and torch read the numerics' variables when they load: this process and every run it starts load
# them portable (td3_ant.py's default for fp32), so that td3_ant.main runs here as its command does
os.environ.update(portable_variables())

import csv  # noqa: E402
import fcntl  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

HOOKED = os.path.join(ROOT, "tests", "hooked_td3_ant.py")  # td3_ant.py that signals itself (signal_at)

# A short Ant run with small networks: the same code paths as the paper's run, seconds instead of hours.
TINY = [
    "--max_timesteps",
    "2000",
    "--start_timesteps",
    "500",
    "--eval_freq",
    "500",
    "--eval_episodes",
    "1",
    "--hidden",
    "32",
    "32",
    "--batch_size",
    "32",
]
# The same on Pendulum (no pybullet, 200-step episodes): for what does not depend on the env, at a third less
# CPU. What pybullet's envs need (rebuilt after each checkpoint for an exact resume) is tested on TINY.
PENDULUM, PENDULUM_NAME = [*TINY, "--env", "Pendulum-v1"], "TD3_Pendulum-v1_0"


def hook_env(signal_at=None):
    """The environment of a run; `signal_at` ("KILL@step:700", "TERM@step:900", "KILL@write:3") makes
    hooked_td3_ant.py send itself that signal there: kills land by step, never by time."""
    env = {k: v for k, v in os.environ.items() if k != "TD3_ANT_TEST_SIGNAL"}
    if signal_at:
        env["TD3_ANT_TEST_SIGNAL"] = signal_at
    return env


def command(args, signal_at=None):
    """td3_ant.py with these arguments; with `signal_at`, through the hook that sends that signal."""
    return [sys.executable, HOOKED if signal_at else SCRIPT, *map(str, args)]


def run_cli(*args, timeout=300, signal_at=None):
    return subprocess.run(
        command(args, signal_at),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=hook_env(signal_at),
    )


def run_main(capsys, *args):
    """td3_ant.main in this process, as run_cli answers: for refusals that come before the config is
    applied to torch (no start-up of a process; the ones after are run_cli's)."""
    import td3_ant

    code = td3_ant.main([str(a) for a in args])
    said = capsys.readouterr()
    return types.SimpleNamespace(returncode=code, stdout=said.out, stderr=said.err)


def start_cli(*args, signal_at=None):
    return subprocess.Popen(
        command(args, signal_at),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=hook_env(signal_at),
    )


def csv_rows(out, name="TD3_AntBulletEnv-v0_0"):
    with open(os.path.join(out, "results", name + ".csv")) as f:
        return list(csv.DictReader(f))


def rewards(out, name="TD3_AntBulletEnv-v0_0"):
    return [(int(r["timesteps"]), r["avg_reward"]) for r in csv_rows(out, name)]


def train_rows(out, name="TD3_AntBulletEnv-v0_0"):
    with open(os.path.join(out, "results", name + "_train.csv")) as f:
        return list(csv.DictReader(f))


def record(out, name="TD3_AntBulletEnv-v0_0"):
    """The run record results/<name>.json, as the tools read it."""
    with open(os.path.join(out, "results", name + ".json")) as f:
        return json.load(f)


def cpuinfo():
    """The first processor's fields of /proc/cpuinfo, read here as the tests' own reference."""
    with open("/proc/cpuinfo") as f:
        return {
            k.strip(): v.strip()
            for k, _, v in (x.partition(":") for x in f.read().split("\n\n")[0].splitlines())
        }


def log_lines(out, name="TD3_AntBulletEnv-v0_0"):
    """The log without its comment lines and progress lines (those hold wall times)."""
    with open(os.path.join(out, "results", name + ".log")) as f:
        return [x for x in f.read().splitlines() if not x.startswith(("#", "Progress:"))]


class CountingEnv(gym.Env):
    """obs = [steps so far]; terminates after `terminate_at` steps (0: never). For the not_done tests."""

    def __init__(self, terminate_at=0):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.terminate_at, self.n = terminate_at, 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.n = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.n += 1
        return np.array([self.n], np.float32), 1.0, self.n == self.terminate_at, False, {}


gym.register("Terminating-v0", entry_point=CountingEnv, kwargs={"terminate_at": 5}, max_episode_steps=100)
gym.register("Truncating-v0", entry_point=CountingEnv, kwargs={"terminate_at": 0}, max_episode_steps=7)


def pytest_addoption(parser):
    parser.addoption(
        "--runslow", action="store_true", help="also run the slow tests (kills, Ray clusters, emulated CPUs)"
    )


def pytest_collection_modifyitems(config, items):
    """The quick set by default; with --runslow every test, the longest first, so that the two test processes
    (pytest.ini) end together."""
    if not config.getoption("--runslow"):
        skip = pytest.mark.skip(reason="slow: python -m pytest --runslow runs it")
        for item in (item for item in items if item.get_closest_marker("slow")):
            item.add_marker(skip)
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def made_once(tmp_path_factory, key, make):
    """What `make(folder)` returns (JSON), made once per pytest run in a folder of its own and shared by
    the test processes (pytest-xdist): the first to ask makes it under a lock, the others wait and read it.
    For runs the tests only read."""
    base = tmp_path_factory.getbasetemp()
    root = (
        base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    )  # this pytest run's, shared by workers
    folder, done = root / f"shared-{key}", root / f"shared-{key}.json"
    with open(root / f"shared-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            done.write_text(json.dumps(make(str(folder))))
        return json.loads(done.read_text())


@pytest.fixture
def out(tmp_path):
    return str(tmp_path / "run")


def same_run(out, other, name="TD3_AntBulletEnv-v0_0"):
    """Asserts that two runs have the same CSV rewards, log lines and training statistics (all but the
    wall-clock steps/s); True, for `assert same_run(...)`."""
    assert rewards(out, name) == rewards(other, name)
    assert log_lines(out, name) == log_lines(other, name)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in rows]  # noqa: E731
    assert strip(train_rows(out, name)) == strip(train_rows(other, name))
    return True


def process_state(pid):
    """A process's state letter (R, S, T for stopped, Z), or None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(") ", 1)[1][0]
    except (FileNotFoundError, ProcessLookupError):
        return None


def gone(pid):
    return process_state(pid) in (None, "Z")


def wait_for(condition, what, timeout=120):
    """Poll `condition` until it holds; past `timeout` seconds the test fails (a bound, not a measurement)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.1)


@pytest.fixture(scope="session")
def pendulum_baseline(tmp_path_factory):
    """One uninterrupted tiny Pendulum run (200-step episodes), evaluated in-process."""

    def make(folder):
        out = os.path.join(folder, "run")
        assert run_cli(*PENDULUM, "--out", out).returncode == 0
        return out

    return made_once(tmp_path_factory, "pendulum_baseline", make)
