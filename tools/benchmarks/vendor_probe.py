#!/usr/bin/env python3
"""Which of td3_ant.py's products give other bits on another CPU: each forward product of the Ant's actor
and critics (28 observations, 8 actions, Table 1's 400-300 networks), for a batch of 100 and for one row,
as F.linear computes it (MKL) and as `td3_ant.linear` does under portable-v2 (padded, or a broadcast sum),
each a hash of its output on fixed inputs; then a run's step-0 evaluation (10 Ant episodes of its untrained
actor), whose rewards take numpy's OpenBLAS. Run it on two CPUs, or natively and emulated, with the
same variables, and compare the lines:

    env MKL_CBWR=AVX2,STRICT ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 OPENBLAS_CORETYPE=Haswell \
        NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" python tools/benchmarks/vendor_probe.py > here.txt
    env ... qemu-x86_64 -cpu EPYC-Rome "$(command -v python)" tools/benchmarks/vendor_probe.py > rome.txt
    diff here.txt rome.txt

td3_ant.linear takes its portable-v2 path only when the process loaded portable-v2 (td3_ant.PORTABLE);
this probe calls it with that path on whatever was loaded, so the variables above decide MKL's branch."""

import hashlib
import os
import sys

TOOLS = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [os.path.dirname(TOOLS), TOOLS]  # td3_ant.py at the repository's root, records.py in tools/
import td3_ant  # noqa: E402
from records import openblas_core  # noqa: E402

np, torch, F = td3_ant.np, td3_ant.torch, td3_ant.F
LAYERS = {  # (inputs, outputs) of each product of one update and one act()
    "actor l1": (28, 400), "actor l2": (400, 300), "actor l3": (300, 8),
    "critic l1": (36, 400), "critic l2": (400, 300), "critic l3": (300, 1),
}  # fmt: skip


def digest(t: torch.Tensor) -> str:
    return hashlib.sha256(t.contiguous().numpy().tobytes()).hexdigest()[:8]


def main() -> None:
    td3_ant.configure_torch(1)
    print(f"# loaded {td3_ant.NUMERICS_LOADED}; MKL_CBWR={os.environ.get('MKL_CBWR', '(unset)')}")
    for name, (fan_in, fan_out) in LAYERS.items():
        rng = np.random.default_rng(fan_in * 1000 + fan_out)
        p = {k: torch.from_numpy(rng.standard_normal(s).astype(np.float32))
             for k, s in (("l.weight", (fan_out, fan_in)), ("l.bias", (fan_out,)))}  # fmt: skip
        for rows in (100, 1):
            x = torch.from_numpy(rng.standard_normal((rows, fan_in)).astype(np.float32))
            td3_ant.PORTABLE_LOADED = False
            mkl = td3_ant.linear(p, "l", x)
            td3_ant.PORTABLE_LOADED = True
            neutral = td3_ant.linear(p, "l", x)
            print(
                f"{name} {rows:3d}x{fan_in}->{fan_out}: F.linear {digest(mkl)}  portable-v2 {digest(neutral)}"
            )
    # the env's side: the Ant's reward takes np.linalg.norm, numpy's OpenBLAS (OPENBLAS_CORETYPE picks its core)
    cfg = td3_ant.Config()
    obs_dim, act_dim, low, high = td3_ant.env_dims(cfg.env)
    torch.manual_seed(cfg.seed)
    agent = td3_ant.TD3(obs_dim, act_dim, low, high, cfg)  # a run's untrained actor
    average = td3_ant.evaluate_policy(agent.actor.params, cfg.env, cfg.seed, cfg.eval_episodes)
    core = openblas_core()
    print(f"step-0 evaluation of seed {cfg.seed} (portable-v2 products): {average!r}; OpenBLAS core {core}")


if __name__ == "__main__":
    main()
