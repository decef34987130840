#!/usr/bin/env python3
"""Which of td3_ant.py's products give other bits on another CPU: each forward product of the Ant's actor
and critics (28 observations, 8 actions, Table 1's 400-300 networks), for a batch of 100 and for one row,
as F.linear computes it (MKL) and as `td3_ant.linear` does under portable-v2 (padded, or a broadcast sum for
one row), each a hash of its output on fixed inputs. Run it on two CPUs, or natively and emulated, with the
same variables, and compare the lines:

    env MKL_CBWR=AVX2,STRICT ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 \
        NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" python benchmarks/vendor_probe.py > here.txt
    env ... qemu-x86_64 -cpu EPYC-Rome "$(command -v python)" benchmarks/vendor_probe.py > rome.txt
    diff here.txt rome.txt

td3_ant.linear takes its portable-v2 path only when the process loaded portable-v2 (plumbing.PORTABLE);
this probe calls it with that path on whatever was loaded, so the variables above decide MKL's branch."""

import hashlib
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import td3_ant  # noqa: E402

np, torch, F = td3_ant.np, td3_ant.torch, td3_ant.F
LAYERS = {  # (inputs, outputs) of each product of one update and one act()
    "actor l1": (28, 400), "actor l2": (400, 300), "actor l3": (300, 8),
    "critic l1": (36, 400), "critic l2": (400, 300), "critic l3": (300, 1),
}  # fmt: skip


def digest(t: torch.Tensor) -> str:
    return hashlib.sha256(t.contiguous().numpy().tobytes()).hexdigest()[:8]


def main() -> None:
    torch.set_num_threads(1)
    print(f"# loaded {td3_ant.NUMERICS_LOADED}; MKL_CBWR={os.environ.get('MKL_CBWR', '(unset)')}")
    for name, (fan_in, fan_out) in LAYERS.items():
        rng = np.random.default_rng(fan_in * 1000 + fan_out)
        p = {k: torch.from_numpy(rng.standard_normal(s).astype(np.float32))
             for k, s in (("l.weight", (fan_out, fan_in)), ("l.bias", (fan_out,)))}  # fmt: skip
        for rows in (100, 1):
            x = torch.from_numpy(rng.standard_normal((rows, fan_in)).astype(np.float32))
            td3_ant.VENDOR_NEUTRAL = False
            mkl = td3_ant.linear(p, "l", x)
            td3_ant.VENDOR_NEUTRAL = True
            neutral = td3_ant.linear(p, "l", x)
            print(
                f"{name} {rows:3d}x{fan_in}->{fan_out}: F.linear {digest(mkl)}  portable-v2 {digest(neutral)}"
            )


if __name__ == "__main__":
    main()
