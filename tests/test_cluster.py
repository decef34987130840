"""sweep.py against real Ray processes: a head from `ray start`, a node lost mid-grid, the driver killed.

Every Ray here keeps its state in its own short RAY_TMPDIR (not /tmp/ray), and every process a test starts
is stopped by its pid (or its node's handle) when the test ends.
"""

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import types

import pytest

from conftest import HOOKED, ROOT, TINY, gone, process_state, record, rewards, run_cli, wait_for

pytestmark = [
    pytest.mark.xdist_group("cluster"),
    pytest.mark.slow,
]  # one at a time, beside tests/test_sweep.py
SWEEP = os.path.join(ROOT, "tools", "sweep.py")
RAY = os.path.join(os.path.dirname(sys.executable), "ray")
SHORT = [*TINY, "--max_timesteps", "1200", "--eval_freq", "400"]  # Pendulum episodes end at 200, 400, ...
ENV = "Pendulum-v1"
FLAGS = {"td3": [], "nodelay": ["--policy_freq", "1"]}


def clean_env(ray_tmpdir, **extra):
    """What a user's shell gives with nothing exported for Ray, Ray's state kept under `ray_tmpdir` and its
    token in a home of the test's own (`ray_tmpdir`/home: the head writes it there, the drivers read it)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "TD3_ANT_TEST_"))}
    return env | {"RAY_TMPDIR": ray_tmpdir, "HOME": os.path.join(ray_tmpdir, "home")} | extra


def ray_instances(ray_tmpdir):
    """The Ray instances started under `ray_tmpdir`: each has a folder ray/session_<date> there."""
    return {d for d in os.listdir(os.path.join(ray_tmpdir, "ray")) if d.startswith("session_2")}


def grid(out, *args, variants=("td3",), script=None):
    more = ["--script", script] if script else []
    grid_args = ["--envs", ENV, "--variants", *variants, "--seeds", "0", "--out", out, *more, *args]
    return [sys.executable, SWEEP, *map(str, grid_args), "--", *SHORT]


def sweep(command, env, timeout=300):
    return subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def direct(tmp_path_factory):
    """The same runs made directly, once per variant: what every grid here must equal."""
    made = {}

    def rewards_of(variant):
        if variant not in made:
            out = str(tmp_path_factory.mktemp(f"direct_{variant}"))
            r = run_cli(*SHORT, *FLAGS[variant], "--env", ENV, "--seed", 0, "--out", out)
            assert r.returncode == 0, r.stderr
            made[variant] = rewards(out, f"TD3_{ENV}_0")
        return made[variant]

    return rewards_of


def grid_rewards(out, variant):
    return rewards(os.path.join(out, f"{ENV}_{variant}_seed0"), f"TD3_{ENV}_0")


def last_step(run_folder):
    try:
        return rewards(run_folder, f"TD3_{ENV}_0")[-1][0]
    except (FileNotFoundError, IndexError):
        return 0


def finished(run_folder):
    """Its record says so: its last evaluation is in and its final checkpoint saved."""
    try:
        return record(run_folder, f"TD3_{ENV}_0")["status"] == "finished"
    except (FileNotFoundError, ValueError):
        return False


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def generate_token(env):
    """As docs/sweep.md's recipe starts a head: its token in ~/.ray/auth_token first (ray start then uses it)."""
    r = subprocess.run(
        [RAY, "get-auth-token", "--generate"], env=env, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0 and os.path.isfile(os.path.join(env["HOME"], ".ray", "auth_token")), r.stderr


def short_tmpdir():
    tmp = tempfile.mkdtemp(prefix="rt", dir="/tmp")  # Ray's socket paths must stay under 107 characters
    os.mkdir(os.path.join(tmp, "home"))
    return tmp


@contextlib.contextmanager
def ray_node(log, env, *args):
    """`ray start <args> --block`, as docs/sweep.md's cluster recipe runs it; ready once it says so. Stopped at
    the end by SIGTERM to its pid (SIGKILL to its process group if that does not end it in a minute)."""
    with open(log, "w") as f:
        dashboard = ["--include-dashboard=false"] if "--head" in args else []
        proc = subprocess.Popen([RAY, "start", *args, *dashboard, "--block"], env=env,
                                stdout=f, stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    try:

        def started():
            assert proc.poll() is None, open(log).read()
            return "Ray runtime started" in open(log).read()

        wait_for(started, "a ray start")
        yield proc
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="module")
def head(tmp_path_factory):
    """A head as a user starts it; its runs (of the hooked script) stop themselves at step 600, the first
    one only."""
    tmp, port, logs = short_tmpdir(), free_port(), tmp_path_factory.mktemp("head")
    env = clean_env(tmp, TD3_ANT_TEST_SIGNAL="STOP@step:600", TD3_ANT_TEST_SIGNAL_ONCE=str(logs / "fired"))
    generate_token(env)
    try:
        with ray_node(logs / "head.log", env, "--head", "--port", str(port), "--num-cpus", "2"):
            yield types.SimpleNamespace(address=f"127.0.0.1:{port}", tmp=tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def test_the_sweep_joins_a_head_by_its_address_and_by_auto(head, direct, tmp_path):
    out, before = tmp_path / "runs", ray_instances(head.tmp)
    by_address = sweep(grid(out, "--address", head.address), clean_env(head.tmp))
    assert by_address.returncode == 0, by_address.stdout + by_address.stderr
    by_auto = sweep(grid(out, "--address", "auto", variants=["nodelay"]), clean_env(head.tmp))
    assert by_auto.returncode == 0, by_auto.stdout + by_auto.stderr
    assert ray_instances(head.tmp) == before  # both ran on the head, no Ray of their own
    assert grid_rewards(out, "td3") == direct("td3")
    assert grid_rewards(out, "nodelay") == direct("nodelay")


def test_a_driver_without_the_heads_token_is_refused_in_one_line(head, tmp_path):
    home = tmp_path / "home"  # no ~/.ray/auth_token, no RAY_AUTH_TOKEN: as on a node not given the token
    home.mkdir()
    out = tmp_path / "runs"
    # Ray asks a head that refuses the driver 20 times, 2 s apart, before it gives up: here twice
    r = sweep(
        grid(out, "--address", head.address),
        clean_env(head.tmp, HOME=str(home), RAY_NUM_REDIS_GET_RETRIES="2"),
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "refused this driver's authentication token; set RAY_AUTH_TOKEN" in r.stderr
    assert not out.exists()


def test_without_address_the_sweep_starts_its_own_ray_beside_a_live_head(head, direct, tmp_path):
    """RAY_ADDRESS exported and the head's ray_current_cluster file present: still a local Ray of its own."""
    before = ray_instances(head.tmp)
    out = tmp_path / "runs"
    r = sweep(grid(out, "--num_cpus", "1"), clean_env(head.tmp, RAY_ADDRESS=head.address))
    assert r.returncode == 0, r.stdout + r.stderr
    assert len(ray_instances(head.tmp) - before) == 1  # a new Ray was started, not the head joined
    assert grid_rewards(out, "td3") == direct("td3")


def stopped_run(out, names, proc):
    """The pid of the run (one of `names` under `out`) that has stopped itself (SIGSTOP), and its name."""
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        for name in names:
            lock = os.path.join(out, name, f".td3_ant-TD3_{ENV}_0.lock")
            pid = open(lock).read().strip() if os.path.exists(lock) else ""
            if pid and process_state(pid) == "T":
                return int(pid), name
        time.sleep(0.1)
    raise AssertionError("no run stopped itself at step 600")


def let_go(pid):
    """A stopped run whose Ray worker is gone: sweep.py has it killed with its worker (PR_SET_PDEATHSIG).
    Killed here if not, so that no stopped process is left holding its lock."""
    try:
        wait_for(lambda: gone(pid), "the stopped run died with its Ray worker")
    finally:
        if not gone(pid):
            os.kill(pid, signal.SIGKILL)


def lose_node(node, run_pid):
    """As if the machine went: SIGKILL to the node's processes (its `ray start` group) and to the Ray worker
    running the run; the run itself dies with the worker."""
    with open(f"/proc/{run_pid}/stat") as f:
        worker = int(f.read().rsplit(") ", 1)[1].split()[1])  # the run's parent: the Ray worker
    os.kill(worker, signal.SIGKILL)
    os.killpg(node.pid, signal.SIGKILL)


def resumed_at(log):
    return int(log.split("# resumed at step ", 1)[1].split()[0])


def test_a_driver_killed_mid_grid_on_a_cluster_continues_with_the_same_command(head, direct, tmp_path):
    out = str(tmp_path / "runs")
    command = grid(out, "--address", head.address, variants=["td3", "nodelay"], script=HOOKED)
    names = [f"{ENV}_{v}_seed0" for v in ("td3", "nodelay")]
    driver = subprocess.Popen(command, cwd=ROOT, env=clean_env(head.tmp), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        pid, name = stopped_run(out, names, driver)  # one run stopped itself at step 600 ...
        other = next(n for n in names if n != name)
        wait_for(lambda: finished(os.path.join(out, other)), "the other run ended")
    finally:
        driver.kill()  # ... the other has finished: the driver dies mid-grid
        driver.wait()
    let_go(pid)  # Ray ends a dead driver's runs (SIGKILL)
    again = sweep(command, clean_env(head.tmp))
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{other}: finished (1200 steps), skipped" in again.stdout
    assert f"{name}: continues from its checkpoint" in again.stdout
    log = open(os.path.join(out, name, "results", f"TD3_{ENV}_0.log")).read()
    assert resumed_at(log) == 400  # the last checkpoint at an episode end
    for variant in ("td3", "nodelay"):
        assert grid_rewards(out, variant) == direct(variant)


def test_a_node_lost_mid_grid_loses_nothing_and_the_sweep_names_the_retry(direct, tmp_path):
    """A head and a second node of one CPU each, the second given the head's token as docs/sweep.md says; the
    run on the second node stops itself at step 600 and the node is killed: its run is retried on the
    head, continues from its checkpoint and ends as the direct run."""
    tmp, port, out = short_tmpdir(), free_port(), str(tmp_path / "runs")
    home = tmp_path / "home"  # the second node's own home: no ~/.ray/auth_token there
    home.mkdir()
    try:
        generate_token(clean_env(tmp))
        with ray_node(
            tmp_path / "head.log", clean_env(tmp), "--head", "--port", str(port), "--num-cpus", "1"
        ):
            token = open(os.path.join(tmp, "home", ".ray", "auth_token")).read().strip()
            node_env = clean_env(tmp, HOME=str(home), RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=token)
            node_env["TD3_ANT_TEST_SIGNAL"] = "STOP@step:600"  # for the runs on this node only
            with ray_node(
                tmp_path / "node.log", node_env, "--address", f"127.0.0.1:{port}", "--num-cpus", "1"
            ) as node:
                command = grid(
                    out, "--address", f"127.0.0.1:{port}", variants=["td3", "nodelay"], script=HOOKED
                )
                driver = subprocess.Popen(command, cwd=ROOT, env=clean_env(tmp), stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True)  # fmt: skip
                try:
                    pid, name = stopped_run(out, [f"{ENV}_{v}_seed0" for v in ("td3", "nodelay")], driver)
                    lose_node(node, pid)
                    let_go(pid)  # its run dies with its Ray worker (SIGKILL)
                    stdout, stderr = driver.communicate(timeout=300)
                finally:
                    if driver.poll() is None:
                        driver.kill()
                        driver.wait()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    assert driver.returncode == 0, stdout + stderr
    retried = [line for line in stdout.splitlines() if "retried" in line]
    assert len(retried) == 1 and retried[0].startswith(f"{name}: retried on node "), stdout
    assert retried[0].endswith("was lost"), retried[0]
    assert "raylet" not in (stdout + stderr).lower() and stderr == "", stdout + stderr
    log = open(os.path.join(out, name, "results", f"TD3_{ENV}_0.log")).read()
    assert resumed_at(log) == 400
    for variant in ("td3", "nodelay"):
        assert grid_rewards(out, variant) == direct(variant)


BLOCKER = """
import sys, time, ray
ray.init(address=sys.argv[3])

@ray.remote(num_cpus=1)
def hold(path):
    open(path, "w").close()
    time.sleep(3600)

ray.get([hold.remote(f"{sys.argv[1]}.{i}") for i in range(int(sys.argv[2]))])
"""


def test_a_stop_while_the_runs_wait_for_a_busy_cluster_ends_the_sweep_without_them(head, tmp_path):
    """Another driver holds every CPU of the head: the grid's run waits in Ray's queue, and SIGTERM ends the
    sweep then, not once a CPU is free (the queued run is cancelled: nothing of it is written)."""
    held, out = tmp_path / "held", tmp_path / "runs"
    command = [sys.executable, "-c", BLOCKER, str(held), "2", head.address]
    with open(tmp_path / "blocker.log", "w") as log:
        blocker = subprocess.Popen(command, env=clean_env(head.tmp, RAY_AUTH_MODE="token"),
                                   stdout=subprocess.DEVNULL, stderr=log)  # fmt: skip
    driver = None
    try:
        wait_for(lambda: all(os.path.exists(f"{held}.{i}") for i in range(2)), "the blocker holds 2 CPUs")
        driver = subprocess.Popen(grid(out, "--address", head.address), cwd=ROOT, env=clean_env(head.tmp),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        assert driver.stdout.readline().endswith("starts\n")  # submitted ...
        assert driver.stdout.readline().startswith(f"{ENV}_td3_seed0:       0/1200 steps")  # ... and queued
        driver.send_signal(signal.SIGTERM)
        stdout, stderr = driver.communicate(timeout=120)  # a bound: without the cancel it waits an hour
    finally:
        for proc in (driver, blocker):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert (
        driver.returncode == 128 + signal.SIGTERM
        and "stopped: a run goes on from its last checkpoint" in stdout
    ), stderr
    assert not os.path.exists(out / f"{ENV}_td3_seed0" / "results")  # it never started


def test_a_stop_while_a_lost_nodes_retry_waits_for_a_busy_cluster_ends_the_sweep(direct, tmp_path):
    """Another driver holds the head's one CPU; the grid's run goes to a second node, stops itself at step
    600, and the node is lost: its retry waits in Ray's queue. SIGTERM then ends the sweep (the retry is
    cancelled: it never starts), not once a CPU is free; the same command later continues the run."""
    tmp, port, out, held = short_tmpdir(), free_port(), str(tmp_path / "runs"), tmp_path / "held"
    home = tmp_path / "home"
    home.mkdir()
    blocker = driver = None
    try:
        generate_token(clean_env(tmp))
        with ray_node(
            tmp_path / "head.log", clean_env(tmp), "--head", "--port", str(port), "--num-cpus", "1"
        ):
            address = f"127.0.0.1:{port}"
            with open(tmp_path / "blocker.log", "w") as log:
                blocker = subprocess.Popen([sys.executable, "-c", BLOCKER, str(held), "1", address],
                                           env=clean_env(tmp, RAY_AUTH_MODE="token"),
                                           stdout=subprocess.DEVNULL, stderr=log)  # fmt: skip
            wait_for(lambda: os.path.exists(f"{held}.0"), "the blocker holds the head's CPU")
            token = open(os.path.join(tmp, "home", ".ray", "auth_token")).read().strip()
            node_env = clean_env(tmp, HOME=str(home), RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=token)
            node_env["TD3_ANT_TEST_SIGNAL"] = "STOP@step:600"
            with ray_node(tmp_path / "node.log", node_env, "--address", address, "--num-cpus", "1") as node:
                command = grid(out, "--address", address, script=HOOKED)
                driver = subprocess.Popen(command, cwd=ROOT, env=clean_env(tmp), stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True)  # fmt: skip
                pid, name = stopped_run(out, [f"{ENV}_td3_seed0"], driver)
                lose_node(node, pid)
                let_go(pid)
                driver.send_signal(signal.SIGTERM)
                # a bound: without the cancel it waits an hour
                stdout, stderr = driver.communicate(timeout=120)
            blocker.kill()
            blocker.wait()
            again = sweep(command, clean_env(tmp))  # the head's CPU is free now
    finally:
        for proc in (driver, blocker):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    assert (
        driver.returncode == 128 + signal.SIGTERM
        and "stopped: a run goes on from its last checkpoint" in stdout
    ), stderr
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{name}: continues from its checkpoint" in again.stdout
    log = open(os.path.join(out, name, "results", f"TD3_{ENV}_0.log")).read()
    assert log.count("# resumed at step ") == 1 and resumed_at(log) == 400  # the cancelled retry never ran
    assert grid_rewards(out, "td3") == direct("td3")
