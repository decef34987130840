"""--numerics: portable (the default for fp32) and native, set before numpy and torch load, named with the
exact CPU in the log header and the run record; a resume that would switch them is refused."""

import os
import subprocess
import sys

import pytest

import plumbing
import td3_ant
from conftest import PENDULUM, PENDULUM_NAME, ROOT, SCRIPT, record, rewards, run_cli


def header(out):
    with open(os.path.join(out, "results", PENDULUM_NAME + ".log")) as f:
        return [line for line in f.read().splitlines() if line.startswith("# ")]


def test_portable_is_the_default_for_fp32_and_native_for_bf16():
    assert td3_ant.Config().numerics == "portable-v2"  # recorded by version
    assert td3_ant.Config(numerics="portable").numerics == "portable-v2"
    assert td3_ant.Config(numerics="portable-v1").numerics == "portable-v1"
    assert td3_ant.Config(precision="bf16").numerics == "native"
    assert td3_ant.Config(numerics="native").numerics == "native"
    with pytest.raises(td3_ant.UsageError, match="--numerics portable is for fp32"):
        td3_ant.Config(precision="bf16", numerics="portable")
    with pytest.raises(
        td3_ant.UsageError, match="--numerics must be portable, portable-v2, portable-v1 or native"
    ):
        td3_ant.Config(numerics="exact")


def test_portable_sets_every_variable_and_native_removes_them():
    env = plumbing.numerics_env("portable", {"PATH": "/bin", "MKL_CBWR": "COMPATIBLE"})
    assert env == {"PATH": "/bin", **plumbing.PORTABLE} and plumbing.numerics_of(env) == "portable-v2"
    assert plumbing.PORTABLE["MKL_CBWR"] == "AVX2,STRICT"
    v1 = plumbing.numerics_env("portable-v1", env)
    assert v1 == {"PATH": "/bin", **plumbing.PORTABLE_V1} and plumbing.numerics_of(v1) == "portable-v1"
    assert plumbing.numerics_env("native", env) == {"PATH": "/bin"}
    assert plumbing.numerics_of({"PATH": "/bin"}) == "native"
    assert plumbing.numerics_of({"MKL_CBWR": "AVX2"}) == "mixed"
    assert td3_ant.NUMERICS_LOADED == "portable-v2"  # conftest set them before numpy and torch loaded here
    assert td3_ant.VENDOR_NEUTRAL and plumbing.openblas_core() == "Haswell"


def test_a_command_started_without_the_variables_starts_again_with_them(tmp_path):
    """The user's shell sets none of them: the run is still portable, the worker too, and the log says so."""
    out = str(tmp_path / "run")
    env = plumbing.numerics_env("native", os.environ)
    done = subprocess.run([sys.executable, SCRIPT, *PENDULUM, "--async_eval", "--out", out], env=env,
                          capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = header(out)
    held = " ".join(f"{k}={v.replace(' ', ',')}" for k, v in plumbing.PORTABLE.items())
    assert any(line.startswith(f"# numerics: portable-v2 ({held}; ") for line in lines)
    assert "torch CPU capability AVX2" in next(line for line in lines if line.startswith("# cpu: "))
    made = record(out, PENDULUM_NAME)
    assert made["config"]["numerics"] == "portable-v2" and made["libraries"]["mkl"] != "none"


def test_a_native_run_names_its_cpu_exactly_and_its_resume_keeps_its_numerics(tmp_path):
    """The header and record name the CPU exactly; a resume that would switch the numerics is refused and
    leaves the run as it was; a checkpoint made before --numerics resumes as native."""
    import torch

    out = str(tmp_path / "run")
    first = [*PENDULUM, "--max_timesteps", "1000", "--out", out]
    assert run_cli(*first, "--numerics", "native").returncode == 0
    info, made = plumbing.cpu_info(), record(out, PENDULUM_NAME)
    cpu = made["cpu"]  # fields, as /proc/cpuinfo has them
    assert made["config"]["numerics"] == "native" and (cpu["vendor"], cpu["model_name"]) == (
        info["vendor_id"],
        info["model name"],
    )
    assert [cpu[k] for k in ("family", "model", "stepping")] == [
        int(info[k]) for k in ("cpu family", "model", "stepping")
    ]
    assert cpu["flags"] == [f for f in plumbing.NUMBER_FLAGS if f in info["flags"].split()]
    exact = (
        f"{info['vendor_id']} family {info['cpu family']} model {info['model']} stepping {info['stepping']}"
    )
    assert (
        f"# cpu: {info['model name']} ({exact}, {' '.join(cpu['flags'])}); torch CPU capability "
        in "\n".join(header(out))
    )
    native = f"# numerics: native (each library's own kernels for this CPU); {plumbing.library_label(made['libraries'])}; numpy's OpenBLAS core "
    assert any(line.startswith(native) for line in header(out))
    refused = run_cli(*first, "--max_timesteps", "1500", "--resume", "--numerics", "portable")
    assert refused.returncode == 2 and refused.stdout == ""
    assert refused.stderr == (
        "td3_ant.py: error: --resume: --numerics is 'portable-v2' but the run under --out has 'native'\n"
    )
    assert record(out, PENDULUM_NAME)["steps"] == 1000  # the run is as it was
    state = os.path.join(out, "checkpoints", PENDULUM_NAME, "state.pt")
    saved = torch.load(state, weights_only=True)
    del saved["config"]["numerics"]  # as a checkpoint made before the flag
    torch.save(saved, state)
    assert run_cli(*first, "--max_timesteps", "1500", "--resume").returncode == 0
    assert record(out, PENDULUM_NAME)["config"]["numerics"] == "native"


def test_a_checkpoint_recorded_as_portable_resumes_under_portable_v1(tmp_path):
    """A record or checkpoint saying "portable" ran portable-v1: its resume goes on under portable-v1, bit
    for bit as the same resume of a checkpoint that names portable-v1 (and not as one under portable-v2)."""
    import torch

    resumed = {}
    for says in ("portable", "portable-v1", "portable-v2"):
        out = str(tmp_path / says)
        assert (
            run_cli(
                *PENDULUM, "--max_timesteps", "1000", "--out", out, "--numerics", "portable-v1"
            ).returncode
            == 0
        )
        assert any(line.startswith("# numerics: portable-v1 (MKL_CBWR=AVX2 ") for line in header(out))
        state = os.path.join(out, "checkpoints", PENDULUM_NAME, "state.pt")
        saved = torch.load(state, weights_only=True)
        saved["config"]["numerics"] = says  # "portable": as such a checkpoint says
        torch.save(saved, state)
        assert run_cli(*PENDULUM, "--out", out, "--max_timesteps", "1500", "--resume").returncode == 0
        assert record(out, PENDULUM_NAME)["config"]["numerics"] == (
            "portable-v1" if says == "portable" else says
        )
        resumed[says] = rewards(out, PENDULUM_NAME)
    assert resumed["portable"] == resumed["portable-v1"] != resumed["portable-v2"]


def test_outside_the_guarantee_is_named():
    assert plumbing.outside_guarantee({"flags": ["sse2", "avx"]}) == "a CPU without avx2 and fma"
    assert plumbing.outside_guarantee({"machine": "aarch64", "flags": []}) == "a aarch64 CPU"
    intel, amd = ({"vendor": v, "flags": ["avx2", "fma"]} for v in ("GenuineIntel", "AuthenticAMD"))
    assert plumbing.outside_guarantee(intel) == plumbing.outside_guarantee(amd) == ""
    assert plumbing.outside_guarantee(amd, "portable-v1") == ""
    assert plumbing.outside_guarantee(intel, "portable-v1") == (
        "a GenuineIntel CPU (portable-v1 agrees between AMD CPUs only)"
    )
    assert plumbing.outside_guarantee({"vendor": "HygonGenuine", "flags": ["avx2", "fma"]}) == (
        "a HygonGenuine CPU (portable-v2 is made for Intel and AMD CPUs)"
    )
    unknown = plumbing.cpu_fields({})  # no /proc/cpuinfo
    assert plumbing.cpu_label(unknown) == "unknown (model unknown)" and unknown["flags"] == []
