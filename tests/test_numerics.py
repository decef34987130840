"""--numerics: portable (the default for fp32) and native, set before numpy and torch load, named with the
exact CPU in the log header and the run record; a resume that would switch them is refused."""

import os
import re
import subprocess
import sys

import pytest

import records
import td3_ant
from conftest import PENDULUM, PENDULUM_NAME, ROOT, SCRIPT, cpuinfo, record, run_cli


def header(out):
    with open(os.path.join(out, "results", PENDULUM_NAME + ".log")) as f:
        return [line for line in f.read().splitlines() if line.startswith("# ")]


def test_portable_is_the_default_for_fp32_and_native_for_bf16():
    assert td3_ant.Config().numerics == "portable-v2"  # recorded by version
    assert td3_ant.Config(numerics="portable").numerics == "portable-v2"
    assert td3_ant.Config(precision="bf16").numerics == "native"
    assert td3_ant.Config(numerics="native").numerics == "native"
    with pytest.raises(td3_ant.UsageError, match="--numerics portable is for fp32"):
        td3_ant.Config(precision="bf16", numerics="portable")
    with pytest.raises(td3_ant.UsageError, match="--numerics must be portable, portable-v2 or native"):
        td3_ant.Config(numerics="exact")


def test_portable_sets_every_variable_and_native_removes_them():
    env = td3_ant.numerics_env("portable", {"PATH": "/bin", "MKL_CBWR": "COMPATIBLE"})
    assert env == {"PATH": "/bin", **td3_ant.PORTABLE} and td3_ant.numerics_of(env) == "portable-v2"
    assert td3_ant.PORTABLE["MKL_CBWR"] == "AVX2,STRICT"
    assert td3_ant.numerics_env("native", env) == {"PATH": "/bin"}
    assert td3_ant.numerics_of({"PATH": "/bin"}) == "native"
    assert td3_ant.numerics_of({"MKL_CBWR": "AVX2"}) == "mixed"
    for name in td3_ant.CLEARED:  # another kernel choice beside the portable ones: not portable, and cleared
        chosen = {**td3_ant.PORTABLE, name: "AVX512_CORE"}
        assert td3_ant.numerics_of(chosen) == "mixed"
        assert td3_ant.numerics_env("portable", chosen) == td3_ant.PORTABLE
    assert td3_ant.NUMERICS_LOADED == "portable-v2"  # conftest set them before numpy and torch loaded here
    assert td3_ant.PORTABLE_LOADED and records.openblas_core() == "Haswell"


def test_a_command_started_without_the_variables_sets_them_itself(tmp_path):
    """The user's shell sets none of them, and a kernel choice of its own: the run is still portable, and the
    log says so."""
    out = str(tmp_path / "run")
    env = td3_ant.numerics_env("native", os.environ) | {"DNNL_MAX_CPU_ISA": "AVX512_CORE"}
    done = subprocess.run([sys.executable, SCRIPT, *PENDULUM, "--out", out], env=env,
                          capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = header(out)
    held = " ".join(f"{k}={v.replace(' ', ',')}" for k, v in td3_ant.PORTABLE.items())
    assert any(line.startswith(f"# numerics: portable-v2 ({held}); torch ") for line in lines)
    assert "torch CPU capability AVX2" in next(line for line in lines if line.startswith("# cpu: "))
    made = record(out, PENDULUM_NAME)
    assert made["config"]["numerics"] == "portable-v2" and made["libraries"]["mkl"] != "none"


@pytest.mark.parametrize(
    "flags", [[], ["--precision", "fp32"], ["--numerics", "portable"], ["--precision", "bf16"]]
)
def test_a_command_loads_torch_once(flags):
    """Its flags say its numerics before numpy and torch load: no start again (an unknown env ends it after
    the numerics are settled)."""
    command = [sys.executable, "-X", "importtime", SCRIPT, *flags, "--env", "Nope-v0"]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 2 and "unknown --env 'Nope-v0'" in done.stderr
    assert len(re.findall(r"^import time:.*\| torch$", done.stderr, re.M)) == 1


@pytest.mark.slow
def test_a_native_run_names_its_cpu_exactly_and_its_resume_keeps_its_numerics(tmp_path):
    """The header and record name the CPU exactly; a resume that would switch the numerics is refused and
    leaves the run as it was."""
    out = str(tmp_path / "run")
    first = [*PENDULUM, "--max_timesteps", "1000", "--out", out]
    assert run_cli(*first, "--numerics", "native").returncode == 0
    info, made = cpuinfo(), record(out, PENDULUM_NAME)
    cpu = made["cpu"]  # fields, as /proc/cpuinfo has them
    assert made["config"]["numerics"] == "native" and (cpu["vendor"], cpu["model_name"]) == (
        info["vendor_id"],
        info["model name"],
    )
    assert [cpu[k] for k in ("family", "model", "stepping")] == [
        int(info[k]) for k in ("cpu family", "model", "stepping")
    ]
    assert cpu["flags"] == [f for f in td3_ant.NUMBER_FLAGS if f in info["flags"].split()]
    exact = (
        f"{info['vendor_id']} family {info['cpu family']} model {info['model']} stepping {info['stepping']}"
    )
    assert (
        f"# cpu: {info['model name']} ({exact}, {' '.join(cpu['flags'])}); torch CPU capability "
        in "\n".join(header(out))
    )
    native = f"# numerics: native; {records.library_label(made['libraries'])}"
    assert native in header(out)
    refused = run_cli(*first, "--max_timesteps", "1500", "--resume", "--numerics", "portable")
    assert refused.returncode == 2 and refused.stdout == ""
    assert refused.stderr == (
        "td3_ant.py: error: --resume: --numerics is 'portable' but the run under --out has 'native'\n"
    )
    assert record(out, PENDULUM_NAME)["steps"] == 1000  # the run is as it was
    assert run_cli(*first, "--max_timesteps", "1500", "--resume").returncode == 0
    assert record(out, PENDULUM_NAME)["config"]["numerics"] == "native"


@pytest.mark.slow
def test_a_checkpoint_of_an_older_format_is_refused_in_one_line(tmp_path):
    """A checkpoint made by an older td3_ant.py (its format is not the current one) is refused, the run left
    as it was."""
    import torch

    out = str(tmp_path / "run")
    assert run_cli(*PENDULUM, "--max_timesteps", "1000", "--out", out).returncode == 0
    state = os.path.join(out, "checkpoints", PENDULUM_NAME, "state.pt")
    saved = torch.load(state, weights_only=True)
    torch.save(saved | {"format": "td3_ant-checkpoint-v3"}, state)
    refused = run_cli(*PENDULUM, "--out", out, "--max_timesteps", "1500", "--resume")
    assert refused.returncode == 2 and refused.stderr == (
        f"td3_ant.py: error: --resume: {state} is not a td3_ant-checkpoint-v5 checkpoint (format: td3_ant-checkpoint-v3); "
        "the td3_ant.py that wrote it resumes it\n"
    )
    assert record(out, PENDULUM_NAME)["steps"] == 1000


def test_outside_the_guarantee_is_named():
    assert records.outside_guarantee({"flags": ["sse2", "avx"]}) == "a CPU without avx2 and fma"
    assert records.outside_guarantee({"machine": "aarch64", "flags": []}) == "a aarch64 CPU"
    intel, amd = ({"vendor": v, "flags": ["avx2", "fma"]} for v in ("GenuineIntel", "AuthenticAMD"))
    assert records.outside_guarantee(intel) == records.outside_guarantee(amd) == ""
    assert records.outside_guarantee(amd, "portable-v1") == ""
    assert records.outside_guarantee(intel, "portable-v1") == (
        "a GenuineIntel CPU (portable-v1 agrees between AMD CPUs only)"
    )
    assert records.outside_guarantee({"vendor": "HygonGenuine", "flags": ["avx2", "fma"]}) == (
        "a HygonGenuine CPU (portable-v2 is made for Intel and AMD CPUs)"
    )
    unknown = td3_ant.machine_facts(cpuinfo="/nonexistent")["cpu"]  # no /proc/cpuinfo
    assert records.cpu_label(unknown) == "unknown (model unknown)" and unknown["flags"] == []
