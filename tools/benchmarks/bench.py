#!/usr/bin/env python3
"""How fast td3_ant.py is, as ratios against a plain TD3 timed in the same process.

    python tools/benchmarks/bench.py                  # 1 and 2 threads; about 5 minutes
    python tools/benchmarks/bench.py --threads 1 --updates 200
    python tools/benchmarks/bench.py --checkpoint results/runs/td3_seed0/checkpoints/TD3_AntBulletEnv-v0_0/state.pt

Prints, per thread count: ms per update of (a) the plain TD3 of tools/benchmarks/plain_td3.py (nn.Module
critics, default Adam, Python Polyak loop, numpy batch converted every update) and (b) td3_ant.py's update,
timed alternately, and their ratio; the time of the matrix products inside one td3_ant update (the floor);
env-only steps/s of the environment; and end-to-end learning-phase steps/s of td3_ant.py itself, its
evaluations in the training process. An older td3_ant.py is timed beside this one by peers.py --old.
"""

import argparse
import os
import shutil
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.dirname(HERE)
sys.path[:0] = [os.path.dirname(TOOLS), TOOLS, HERE]  # td3_ant.py at the root, records, plain_td3
import numpy as np  # noqa: E402
import torch  # noqa: E402

import td3_ant  # noqa: E402  (NUMERICS_LOADED: what numpy and torch loaded; main starts again if not asked)
from plain_td3 import NumpyBuffer, PlainTD3  # noqa: E402
from records import cpu_label  # noqa: E402

OBS, ACT, BATCH, FILLED = 28, 8, 100, 100_000  # AntBulletEnv-v0's sizes, Table 1's batch
BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # a CPU with either runs bfloat16 products natively


def cpu_line(cpu: dict) -> str:
    """The CPU, torch's CPU capability, and whether bfloat16 products are native: bench outputs say what
    they were measured on."""
    native = sorted(set(BF16_FLAGS) & set(cpu["flags"]))
    bf16 = f"bf16 native ({', '.join(native)})" if native else "bf16 emulated (--precision bf16 is slower)"
    return f"{cpu_label(cpu)}; torch CPU capability {cpu['torch_capability']}; {bf16}"


def project_update(precision="fp32"):
    cfg = td3_ant.Config(precision=precision)
    agent = td3_ant.TD3(OBS, ACT, -np.ones(ACT), np.ones(ACT), cfg)
    buf = td3_ant.ReplayBuffer(OBS, ACT, 1_000_000)
    buf.rows[:FILLED] = torch.randn(FILLED, buf.width)
    buf.count = FILLED
    return lambda: agent.update(buf.sample(BATCH))


def plain_update():
    agent, buf = PlainTD3(OBS, ACT), NumpyBuffer(OBS, ACT, 1_000_000)
    buf.fill_random(FILLED, np.random.default_rng(0))

    def step():
        agent.train_on(buf.sample(BATCH))

    return step


def ms_per_call(fn, n):
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e3


def matmul_ms(fn, n=100):
    """Self time (ms) and work (MFLOP) of the matrix-product kernels inside `fn`, per call (torch profiler)."""
    from torch.profiler import profile

    with profile(with_flops=True) as prof:
        for _ in range(n):
            fn()
    kernels = [
        e for e in prof.key_averages() if e.key in ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
    ]
    return sum(e.self_cpu_time_total for e in kernels) / n / 1e3, sum(e.flops for e in kernels) / n / 1e6


def gemm_gflops(size=2048, n=10):
    """What this CPU's float32 matrix product reaches on a large square product: the ceiling for the
    update's small ones."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    for _ in range(2):
        a @ b
    t = time.perf_counter()
    for _ in range(n):
        a @ b
    return 2 * size**3 * n / (time.perf_counter() - t) / 1e9


def env_steps_per_s(n=3000):
    env, _ = td3_ant.fresh_env("AntBulletEnv-v0", 0)
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, ACT).astype(np.float32))
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t)
    env.close()
    return rate


def end_to_end_steps_per_s(start=4000, eval_freq=5000, precision="fp32", episodes=10):
    """td3_ant.py's own loop with the paper's evaluations (10 episodes every 5000 steps), learning phase only:
    steps/s between the evaluations at eval_freq and 2 * eval_freq, the evaluation at eval_freq included
    (in the training process, as td3_ant.py evaluates). A run that ends otherwise is a RuntimeError."""
    out = tempfile.mkdtemp(prefix="td3_bench_")
    try:
        cfg = td3_ant.Config(
            max_timesteps=2 * eval_freq,
            start_timesteps=start,
            eval_freq=eval_freq,
            save_model=False,
            out=out,
            threads=torch.get_num_threads(),
            precision=precision,
            eval_episodes=episodes,
            numerics=td3_ant.NUMERICS_LOADED,
        )
        run = td3_ant.Run(cfg)
        with open(os.devnull, "w") as quiet:
            stdout, sys.stdout = sys.stdout, quiet
            try:
                code = td3_ant.run_training(run)
            except td3_ant.ExitError as e:
                code = f"{e.code} ({e})"
            finally:
                sys.stdout = stdout
        walls = {s: w for s, _, w in run.history}
        if code != 0 or 2 * eval_freq not in walls:
            raise RuntimeError(f"the {precision} end-to-end run ended with exit {code}")
        return eval_freq / (walls[2 * eval_freq] - walls[eval_freq])
    finally:
        shutil.rmtree(out, ignore_errors=True)


def trained_update_ms(checkpoint, n=300):
    """td3_ant's update on a trained run's weights, Adam state and buffer, with denormals flushed and not."""
    try:  # a checkpoint of another format (an older td3_ant.py's run) or damaged: said as for --resume
        st = td3_ant.read_checkpoint(checkpoint)
    except td3_ant.UsageError as e:
        raise td3_ant.UsageError(f"--checkpoint: {str(e).removeprefix('--resume: ')}") from None
    run_folder = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(checkpoint))))
    cfg = td3_ant.Config(**dict(st["config"], hidden=tuple(st["config"]["hidden"]), out=run_folder))
    with open(os.devnull, "w") as quiet:
        stdout, sys.stdout = sys.stdout, quiet
        try:
            run = td3_ant.Run(cfg)
            td3_ant.restore(run, st)
        finally:
            sys.stdout = stdout
    agent, buf = run.agent, run.buffer
    out = {}
    for flush in (True, False):
        torch.set_flush_denormal(flush)
        ms_per_call(lambda: agent.update(buf.sample(cfg.batch_size)), 20)
        out[flush] = ms_per_call(lambda: agent.update(buf.sample(cfg.batch_size)), n)
    torch.set_flush_denormal(True)
    return st["run"]["t"], out[True], out[False]


def precision_line(updates: int, rounds: int, emulated_too: bool = False) -> str:
    """--precision fp32 against bf16 on one thread: the update, its products, and the learning phase end to
    end without evaluations (one 1-episode evaluation in the timed interval). Skipped, with why, where bf16
    would not run on this CPU's own bfloat16 instructions (unless emulated_too)."""
    if not set(BF16_FLAGS) & set(td3_ant.machine_facts()["cpu"]["flags"]) and not emulated_too:
        return (
            "1 thread: fp32 against bf16 skipped: this CPU emulates bfloat16 (bf16 runs are several times "
            "slower; --emulated_bf16 times it anyway)"
        )
    if td3_ant.NUMERICS_LOADED != "native":
        return "1 thread: fp32 against bf16 skipped under --numerics portable (bf16 runs native): add --numerics native"
    fp32, bf16 = project_update("fp32"), project_update("bf16")
    ms_per_call(fp32, 30), ms_per_call(bf16, 30)
    t32, t16 = [], []
    for _ in range(rounds):
        t32.append(ms_per_call(fp32, updates))
        t16.append(ms_per_call(bf16, updates))
    a, b = np.median(t32), np.median(t16)
    (mm32, _), (mm16, _) = matmul_ms(fp32), matmul_ms(bf16)
    e32, e16 = (end_to_end_steps_per_s(precision=p, episodes=1) for p in ("fp32", "bf16"))
    return (
        f"1 thread: update fp32 {a:.2f} ms, bf16 {b:.2f} ms ({a / b:.2f}x; products "
        f"{mm32:.2f} -> {mm16:.2f} ms) | learning phase end to end: fp32 {e32:.0f} steps/s, bf16 {e16:.0f} "
        f"({e16 / e32:.2f}x)"
    )


def profile_updates(n=100):
    """Where one update's time goes, fp32 and bf16, 1 thread: the torch profiler's top operators."""
    from torch.profiler import profile

    print(cpu_line(td3_ant.machine_facts()["cpu"]))
    for precision in ("fp32", "bf16"):
        fn = project_update(precision)
        ms_per_call(fn, 30)
        with profile() as prof:
            for _ in range(n):
                fn()
        print(f"--precision {precision}, {n} updates:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


def main():
    try:
        return bench()
    except RuntimeError as e:  # a run that ended early: one line that names it
        sys.stderr.write(f"bench.py: error: {e}\n")
        return 1
    except td3_ant.UsageError as e:  # bad input: a --checkpoint this td3_ant.py cannot read
        sys.stderr.write(f"bench.py: error: {e}\n")
        return 2


def bench():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--updates", type=int, default=300, help="updates per timing round")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of (a) and (b)")
    parser.add_argument(
        "--checkpoint",
        default="",
        help="a run's checkpoints/<run>/state.pt: also time the "
        "update on its trained weights, denormals flushed and not",
    )
    parser.add_argument(
        "--profile", action="store_true", help="only: the operator profile of the fp32 and bf16 updates"
    )
    parser.add_argument(
        "--emulated_bf16",
        action="store_true",
        help="time fp32 against bf16 also on a CPU that emulates bfloat16 (minutes)",
    )
    parser.add_argument(
        "--numerics",
        default="portable",
        choices=td3_ant.NUMERICS,
        help="as td3_ant.py's (default: portable)",
    )
    args = parser.parse_args()
    # this process, started again if need be; named as td3_ant.NUMERICS_LOADED names it (portable-v2)
    td3_ant.restart_with_numerics(td3_ant.Config(numerics=args.numerics).numerics, command_line=True)
    if args.profile:
        td3_ant.configure_torch(1)
        return profile_updates()
    cpu = cpu_line(td3_ant.machine_facts()["cpu"])
    print(
        f"{cpu}; {td3_ant.NUMERICS_LOADED} numerics; torch {torch.__version__}, {os.cpu_count()} CPUs; "
        f"batch {BATCH}, 400-300, Ant sizes"
    )
    print(f"env only: AntBulletEnv-v0 {env_steps_per_s():.0f} steps/s (random actions)")
    for threads in map(int, args.threads.split(",")):
        td3_ant.configure_torch(threads)
        torch.manual_seed(0)
        fast, plain = project_update(), plain_update()
        ms_per_call(fast, 30), ms_per_call(plain, 30)  # warm-up
        t_fast, t_plain = [], []
        for _ in range(args.rounds):
            t_plain.append(ms_per_call(plain, args.updates))
            t_fast.append(ms_per_call(fast, args.updates))
        a, b = np.median(t_plain), np.median(t_fast)
        mm, mflop = matmul_ms(fast)
        peak = gemm_gflops()
        e2e = end_to_end_steps_per_s()
        print(
            f"threads {threads}: speed-up (a)/(b) {a / b:.2f}x | (a) plain TD3 update {a:.2f} ms | "
            f"(b) td3_ant update {b:.2f} ms | matrix products inside (b) {mm:.2f} ms (the floor, "
            f"{100 * mm / b:.0f}% of it: {mflop:.0f} MFLOP at {mflop / mm:.0f} GFLOP/s; a 2048^3 product runs at "
            f"{peak:.0f} GFLOP/s, so {mflop / peak:.2f} ms at best) | td3_ant.py learning phase end to end, "
            f"paper's evaluations included: {e2e:.0f} steps/s"
        )
    td3_ant.configure_torch(1)
    print(precision_line(args.updates, args.rounds, args.emulated_bf16))
    if args.checkpoint:
        step, flushed, raw = trained_update_ms(args.checkpoint)
        print(
            f"trained weights (step {step}), 1 thread: td3_ant update {flushed:.2f} ms with denormals flushed, "
            f"{raw:.2f} ms without ({raw / flushed:.2f}x)"
        )


if __name__ == "__main__":
    sys.exit(main())
