"""tools/verify.py DIR --until N: a recorded run made again here from scratch and compared line by line, or
(--against) compared with another run of it; a committed portable run made on another CPU model verifies on
this one."""

import csv
import glob
import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

import td3_ant
import verify as verify_tool
from conftest import PENDULUM, PENDULUM_NAME, ROOT, run_cli
from records import cpu_label

VERIFY = os.path.join(ROOT, "tools", "verify.py")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A short portable Pendulum run, recorded."""
    out = str(tmp_path_factory.mktemp("verify") / "run")
    assert run_cli(*PENDULUM, "--out", out).returncode == 0
    return out


def verify(*args, env=None):
    return subprocess.run([sys.executable, VERIFY, *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=300, env=env)  # fmt: skip


def edited_copy(made, tmp_path, edit, name="_train.csv"):
    copy = str(tmp_path / "copy")
    shutil.copytree(os.path.join(made, "results"), os.path.join(copy, "results"))
    path = os.path.join(copy, "results", PENDULUM_NAME + name)
    with open(path) as f:
        text = f.read()
    with open(path, "w") as f:
        f.write(edit(text))
    return copy


def test_a_run_verifies_here_and_an_altered_one_names_its_first_difference(made, tmp_path):
    same = verify(made, "--until", 2000)
    assert same.returncode == 0, same.stderr
    lines = same.stdout.splitlines()
    assert lines[-1].startswith("verify: identical through step 2000 (") and lines[-1].endswith(" lines)")
    assert any(x.startswith("verify: Progress: 2000/2000 steps") for x in lines)  # it shows progress
    with open(os.path.join(made, "results", PENDULUM_NAME + "_train.csv")) as f:
        last = list(csv.DictReader(f))[-1]
    changed = repr(float(last["critic_loss"]) * 2)
    copy = edited_copy(made, tmp_path, lambda text: text.replace(last["critic_loss"], changed))
    differs = verify(copy, "--until", 2000)
    assert differs.returncode == 1
    values = ",".join(last[c] for c in ("timesteps", "critic_loss", "actor_loss", "q_mean"))
    expected = f"verify: differs at step 2000: the run has {'train csv ' + values.replace(last['critic_loss'], changed)!r}, here {'train csv ' + values!r}"
    assert expected in differs.stdout.splitlines()
    assert "verify: the run was made on " in differs.stdout and "; this CPU is " in differs.stdout
    prefix = lambda folder: os.path.join(folder, "results", PENDULUM_NAME)
    assert verify_tool.comparable_lines(prefix(copy), 1500) == verify_tool.comparable_lines(
        prefix(made), 1500
    )
    assert verify_tool.comparable_lines(prefix(copy), 2000) != verify_tool.comparable_lines(
        prefix(made), 2000
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["/no/such/folder", "--until", "5"], "/no/such/folder is not a folder"),
        (["{tmp}", "--until", "5"], "{tmp}: no run record (results/<run>.json); give the --out folder of one recorded run"),
        (["{made}", "--until", "0"], "--until must be 1 to the run's 2000 steps, got 0"),
        (["{made}", "--until", "2001"], "--until must be 1 to the run's 2000 steps, got 2001"),
        (["{made}", "--until", "1e9x"], "argument --until: not a number: '1e9x'"),
        (["{made}", "--until", "5", "--seed", "1"], "unrecognized arguments: --seed 1"),
        (["{made}"], "the following arguments are required: --until"),
    ],
)  # fmt: skip
def test_bad_verify_input_is_one_line_and_exit_2(made, tmp_path, capsys, args, message):
    args = [a.format(tmp=tmp_path, made=made) for a in args]
    try:
        code = verify_tool.main(args)
    except SystemExit as e:  # argparse's refusal, as the command line exits with it
        code = e.code
    said = capsys.readouterr()
    assert (code, said.out) == (2, "")
    assert said.err == f"verify.py: error: {message.format(tmp=tmp_path, made=made)}\n"


def test_a_committed_portable_run_made_on_another_cpu_model_verifies_here():
    """results/measurements/verify/<cpu>/ holds short portable runs (Ant, Table 1's networks, 500 updates), one per CPU
    model that made one. Those made elsewhere are rerun here (this model's own where it is the only one),
    and must be identical to the last line."""
    here = cpu_label(td3_ant.machine_facts()["cpu"])
    folders = sorted(glob.glob(os.path.join(ROOT, "results", "measurements", "verify", "*")))
    assert folders
    made_on = {f: verify_tool.cpus_of(verify_tool.run_record(f)[1]) for f in folders}
    others = [f for f in folders if made_on[f] != here] or folders
    for folder in others:
        done = verify(folder, "--until", 1500)
        assert done.returncode == 0, f"{made_on[folder]} -> {here}: {done.stdout[-600:]}"
        assert "no match is expected" not in done.stdout


def test_ctrl_c_stops_verify_cleanly(made, tmp_path):
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([sys.executable, VERIFY, made, "--until", "2000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)  # fmt: skip
    for line in proc.stdout:  # by progress, never by time: the first Progress line is step 0's
        if line.startswith("verify: Progress:"):
            proc.send_signal(signal.SIGINT)
            break
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert out.splitlines()[-1] == "verify: stopped by SIGINT; nothing compared"
    assert not glob.glob(str(tmp_path / "td3_ant-verify-*"))  # its temporary run is gone


STUBBORN = """import signal, sys, time
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, signal.SIG_IGN)  # a rerun that would not stop: an emulated episode takes hours
print("Progress: 0/2000 steps", flush=True)
time.sleep(600)
"""


def test_a_stop_ends_the_rerun_at_once_whatever_it_is_doing(made, tmp_path):
    script = tmp_path / "stubborn.py"
    script.write_text(STUBBORN)
    call = f"import sys; sys.path.insert(0, 'tools'); import verify; sys.exit(verify.verify_run({made!r}, 2000, {str(script)!r}))"
    proc = subprocess.Popen([sys.executable, "-c", call], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT, env=dict(os.environ, TMPDIR=str(tmp_path)))  # fmt: skip
    try:
        for line in proc.stdout:  # by progress, never by time
            if line.startswith("verify: Progress:"):
                proc.send_signal(signal.SIGTERM)
                break
        out, err = proc.communicate(timeout=120)  # a rerun left to finish would hold verify here
    finally:
        proc.kill()  # a failure here leaves no verify behind (its rerun dies with it)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert out.splitlines()[-1] == "verify: stopped by SIGTERM; nothing compared"
    assert not glob.glob(str(tmp_path / "td3_ant-verify-*"))


def test_where_no_match_is_expected_it_says_so_before_it_starts(made, tmp_path):
    other = {"vendor": "GenuineIntel", "model_name": "Other CPU", "family": 6, "model": 143, "stepping": 8,
             "flags": ["avx2", "fma", "avx512f"], "machine": "x86_64", "torch_capability": "AVX512"}  # fmt: skip

    def native_elsewhere(text):
        record = json.loads(text)
        record["config"]["numerics"] = "native"
        record["machines"] = [{"from_step": 0, "cpu": other}]
        return json.dumps(record)

    copy = edited_copy(made, tmp_path, native_elsewhere, ".json")
    done = verify(copy, "--until", 500)
    lines = done.stdout.splitlines()
    said = [
        k
        for k, x in enumerate(lines)
        if x.startswith(
            "verify: no match is expected here: it was made with native numerics on Other CPU (GenuineIntel family 6 model 143"
        )
    ]
    assert said and said[0] < min(k for k, x in enumerate(lines) if x.startswith("verify: Progress:"))


def test_the_rerun_takes_every_setting_of_the_record_but_where_it_goes():
    config = {"env": "AntBulletEnv-v0", "seed": 3, "start_timesteps": 1000, "max_timesteps": 5000,
              "twin": False, "async_eval": True, "hidden": [400, 300], "lr": 0.001, "threads": 1,
              "out": "/elsewhere", "resume": True, "load_model": "", "tensorboard": True, "save_model": True,
              "numerics": "native"}  # fmt: skip
    args = verify_tool.rerun_args(config, "/tmp/x", 800)
    assert args[:3] == ["--out", "/tmp/x", "--no-save_model"]
    assert " ".join(args[3:]) == ("--env AntBulletEnv-v0 --seed 3 --start_timesteps 800 --max_timesteps 800 "
                                  "--no-twin --hidden 400 300 --lr 0.001 --threads 1 --numerics native")  # fmt: skip


def test_a_portable_v1_run_is_refused_in_one_line_naming_the_script_that_makes_it(made, tmp_path):
    def v1(text):
        record = json.loads(text)
        record["config"]["numerics"] = "portable-v1"
        return json.dumps(record)

    done = verify(edited_copy(made, tmp_path, v1, ".json"), "--until", 500)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == (f"verify.py: error: {tmp_path / 'copy'} was made with --numerics portable-v1, which "
                           "this td3_ant.py does not make; the td3_ant.py of commit 07428e7 does\n")  # fmt: skip


def test_against_compares_two_runs_as_a_rerun_does_the_logs_as_far_as_both_go(made, tmp_path):
    copy = edited_copy(made, tmp_path, lambda text: text)
    same = verify(made, "--against", copy, "--until", 2000)
    assert same.returncode == 0, same.stderr
    assert same.stdout.splitlines()[-1].startswith("verify: identical through step 2000 (")
    assert f"verify: against {copy}, made on " in same.stdout
    cut = str(tmp_path / "cut")
    shutil.copytree(copy, cut)
    log = os.path.join(cut, "results", PENDULUM_NAME + ".log")
    with open(log) as f:
        text = f.read()
    with open(log, "w") as f:  # a log cut short: compared as far as it goes, the CSVs to the end
        f.write(text[: text.index("Total Timesteps: 1200 ")])
    rows = tmp_path / "verified.csv"
    done = verify(made, "--against", cut, "--until", 2000, "--append_to", rows)
    assert done.returncode == 0, done.stdout
    assert done.stdout.splitlines()[-1].endswith("; the logs through step 1000, where one ends)")
    assert list(csv.DictReader(open(rows)))[0]["result"].startswith("identical through step 2000 (")
    differs = verify(
        made,
        "--against",
        edited_copy(made, tmp_path / "x", lambda t: t.replace("0,", "1,", 1)),
        "--until",
        2000,
    )
    assert differs.returncode == 1 and "verify: differs at step " in differs.stdout
    assert "; the other run on " in differs.stdout


def test_against_refuses_a_run_of_another_config_in_one_line(made, tmp_path):
    other = edited_copy(made, tmp_path, lambda text: text.replace('"seed": 0', '"seed": 1'), ".json")
    done = verify(made, "--against", other, "--until", 2000)
    assert (
        done.returncode == 2
        and done.stderr == f"verify.py: error: {other} is not a run of the same config: seed 0 / 1\n"
    )


def test_what_makes_a_match_unexpected():
    here = {"vendor": "AuthenticAMD", "model_name": "AMD EPYC", "family": 26, "model": 2, "stepping": 1,
            "flags": ["avx2", "fma"], "machine": "x86_64", "torch_capability": "AVX2"}  # fmt: skip
    label = "AMD EPYC (AuthenticAMD family 26 model 2 stepping 1, avx2 fma)"
    libs = {"torch": "2.13.0+cpu", "mkl": "2024.2", "numpy": "2.4.6", "libc": "glibc 2.36"}
    made = {"config": {"numerics": "native"}, "machines": [{"from_step": 0, "cpu": here}], "libraries": libs}
    assert verify_tool.cpus_of(made) == label and verify_tool.why_no_match(made, here, libs) == ""
    vm = {"cpu": {"vendor": "unknown", "model_name": "AMD EPYC", "family": None, "model": None, "stepping": None,
                  "flags": [], "torch_capability": "AVX2"}}  # a virtual machine that names only the line  # fmt: skip
    other = dict(made, machines=[{"from_step": 0, **vm}])
    assert verify_tool.cpus_of(other) == "AMD EPYC (model unknown)"
    assert verify_tool.why_no_match(other, here, libs).startswith(
        "it was made with native numerics on AMD EPYC (model unknown)"
    )
    amd, intel = ({"vendor": v, "flags": ["avx2", "fma"]} for v in ("AuthenticAMD", "GenuineIntel"))
    for numerics in ("portable-v2", "portable-v1"):  # any AVX2 CPU of the vendors it holds on
        assert verify_tool.why_no_match(dict(other, config={"numerics": numerics}), amd, libs, "AMD") == ""
    assert (
        verify_tool.why_no_match(dict(other, config={"numerics": "portable-v2"}), intel, libs, "Intel") == ""
    )
    assert verify_tool.why_no_match(
        dict(other, config={"numerics": "portable-v1"}), intel, libs, "Intel"
    ) == (
        "it was made with portable-v1 numerics, and this is a GenuineIntel CPU (portable-v1 agrees between "
        "AMD CPUs only)"
    )
    assert verify_tool.why_no_match(
        dict(made, libraries=libs | {"torch": "2.12.0+cpu"}), here, libs
    ).startswith("it was made with torch 2.12.0+cpu, MKL 2024.2")
    xeon = here | {
        "vendor": "GenuineIntel",
        "model_name": "Intel Xeon",
        "family": 6,
        "model": 143,
        "stepping": 8,
    }
    resumed = dict(made, machines=[*made["machines"], {"from_step": 600, "cpu": xeon}])
    assert verify_tool.cpus_of(resumed) == (
        f"{label} from step 0, Intel Xeon (GenuineIntel family 6 model 143 stepping 8, avx2 fma) from step 600"
    )


def test_emulate_names_the_emulated_cpu_or_refuses_in_one_line(monkeypatch):
    if shutil.which("qemu-x86_64"):
        label, info = verify_tool.emulated_cpu("Haswell")
        assert label.startswith("Intel Core Processor (Haswell) (emulated: qemu-user ")
        assert label.endswith(", -cpu Haswell)") and info["vendor"] == "GenuineIntel"
        assert verify_tool.emulated_cpu("EPYC-Rome")[1]["vendor"] == "AuthenticAMD"
        with pytest.raises(td3_ant.UsageError, match="--emulate Nehalem9: qemu-x86_64 has no such CPU"):
            verify_tool.emulated_cpu("Nehalem9")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(
        td3_ant.UsageError, match=r"--emulate needs qemu-x86_64 \(Debian: apt-get install -y qemu-user\)"
    ):
        verify_tool.emulated_cpu("Haswell")
