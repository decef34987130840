"""--numerics portable-v2 gives the same bits on Intel and AMD CPUs: tests/vendor_workload.py (Ant's products:
updates with critic and actor steps, act(), two short evaluations) run natively and under qemu-user's
emulated Haswell (an Intel CPU with AVX2 and FMA) and EPYC-Rome (an AMD one). The control: under native
numerics this CPU and the other vendor's emulated one differ, so the emulator does show what a vendor
changes."""

import os
import shutil
import subprocess
import sys

import pytest

import td3_ant
from conftest import ROOT

QEMU = shutil.which("qemu-x86_64")
WORKLOAD = os.path.join(ROOT, "tests", "vendor_workload.py")
HOST = td3_ant.machine_facts()["cpu"]["vendor"]
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(QEMU is None, reason="qemu-x86_64 is missing: apt-get install -y qemu-user"),
]


def start(numerics: str, cpu: str | None, updates: int) -> subprocess.Popen:
    """The workload under `numerics`, natively (cpu None) or on qemu's `cpu`; the variables set before it
    starts (a numerics re-exec would leave the emulator)."""
    prefix = [QEMU, "-cpu", cpu] if cpu else []
    return subprocess.Popen([*prefix, sys.executable, WORKLOAD, str(updates)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=td3_ant.numerics_env(numerics, os.environ))  # fmt: skip


def outputs(started: dict) -> dict:
    done = {}
    for name, proc in started.items():
        out, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, f"{name}: {err.strip().splitlines()[-1:]}"
        done[name] = out.splitlines()
    return done


def test_portable_v2_is_bit_identical_natively_and_on_emulated_intel_and_amd_cpus():
    runs = {
        "native": start("portable-v2", None, 2),
        "Haswell": start("portable-v2", "Haswell", 2),
        "EPYC-Rome": start("portable-v2", "EPYC-Rome", 2),
        # the control, act() and the evaluations under native numerics: here and on the other vendor's CPU
        "control here": start("native", None, 0),
        "control other": start("native", "EPYC-Rome" if HOST == "GenuineIntel" else "Haswell", 0),
    }
    found = outputs(runs)
    native = found["native"]
    assert native[0] == "numerics portable-v2, vendor-neutral products: True"
    assert native[1].startswith("evaluation before the updates: ") and native[-1].startswith(
        "evaluation after"
    )
    assert [x.split(":")[0] for x in native[2:4]] == ["update 1", "update 2"] and len(native[3].split()) == 5
    assert found["Haswell"] == native
    assert found["EPYC-Rome"] == native
    control = [found[f"control {cpu}"] for cpu in ("here", "other")]
    assert control[0][0] == "numerics native, vendor-neutral products: False"
    assert control[0][-2].startswith("act: ") and control[0][-2] != control[1][-2]  # MKL's one-row products
