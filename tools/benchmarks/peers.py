#!/usr/bin/env python3
"""The learning phase of td3_ant.py beside stable-baselines3's TD3 and a plain TD3, timed in one process tree.

    pip install -r requirements.txt -r tools/benchmarks/requirements.txt
    python tools/benchmarks/peers.py                 # 3 interleaved reps of 3000 learning steps each
    python tools/benchmarks/peers.py --steps 2000 --reps 3
    python tools/benchmarks/peers.py --only 1 --old OLD/td3_ant.py   # this td3_ant.py against an older one

Each contender runs in a process of its own, one after another, rep after rep: td3_ant.py (--numerics portable,
its default, and native), tools/benchmarks/plain_td3.py's TD3 in a loop of the reference's shape, and
stable-baselines3's TD3, installed and driven, not copied; with --old, an older td3_ant.py too, under
--old_numerics (portable-v1, gone from this td3_ant.py, runs on a copy of commit 07428e7, the last that has
it: records.PORTABLE_V1_COMMIT), with its own defaults (an evaluation worker where it has one). All on
AntBulletEnv-v0 with Table 1's settings: 400-300 ReLU networks, batch 100, Adam 1e-3, one update per
environment step, policy delay 2, target noise 0.2 clipped at 0.5, exploration noise 0.1, a 1e6 buffer, one
torch thread. Each takes --steps random steps, then is timed over the
next --steps steps, which begin with one deterministic evaluation episode (td3_ant.py evaluates there as its
log does; the others are given the same episode). Prints each one's median steps/s over the reps and
td3_ant.py's ratio to each: per rep (the contenders of one rep ran minutes apart, under the same load) and the
median of those per-rep ratios, the figure to quote.
"""

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TOOLS = os.path.dirname(HERE)
ROOT = os.path.dirname(TOOLS)
sys.path[:0] = [ROOT, TOOLS, HERE]  # td3_ant.py at the root, records, plain_td3
import td3_ant  # noqa: E402  (its import registers AntBulletEnv-v0, pybullet's banner silenced)
from records import cpu_label, usage_in_one_line  # noqa: E402

ENV, NAME, SCRIPT = "AntBulletEnv-v0", "TD3_AntBulletEnv-v0_0", os.path.join(ROOT, "td3_ant.py")
CONTENDERS = {  # name -> how it is started: a td3_ant.py and its flags, or this file's --one
    "td3_ant.py": [SCRIPT, "--numerics", "portable"],
    "td3_ant.py --numerics native": [SCRIPT, "--numerics", "native"],
    "plain TD3 (tools/benchmarks/plain_td3.py)": "plain",
    "stable-baselines3 TD3": "sb3",
}


def old_contender(script: str, numerics: str) -> tuple[str, list[str]]:
    """--old: an older td3_ant.py with its own defaults (an evaluation worker process, where it has one):
    what a user of it ran."""
    name = f"old td3_ant.py ({script})" + ("" if numerics == "portable" else f" --numerics {numerics}")
    return name, [script, "--numerics", numerics]


def td3_ant_steps_per_s(command: list[str], steps: int) -> float:
    """A td3_ant.py's own speed column: its train CSV's steps/s over the interval after learning starts."""
    script, *flags = command
    with tempfile.TemporaryDirectory(prefix="td3_peers_") as out:
        argv = ["--max_timesteps", 2 * steps, "--start_timesteps", steps, "--eval_freq", steps, "--eval_episodes",
                1, "--no-save_model", "--threads", 1, "--out", out, *flags]  # fmt: skip
        done = subprocess.run([sys.executable, script, *map(str, argv)], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{script} {' '.join(flags)} exited {done.returncode}: {last(done.stderr)}")
        with open(os.path.join(out, "results", NAME + "_train.csv")) as f:
            return float(list(csv.DictReader(f))[-1]["steps_per_s"])


def last(text: str) -> str:
    return (text.strip().splitlines() or ["no output"])[-1]


def evaluation_episode(env_id: str, act) -> None:
    """One deterministic episode on a fresh env, as td3_ant.py's evaluation runs it."""
    import gymnasium as gym

    env = gym.make(env_id)
    obs, _ = env.reset(seed=100)
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(act(obs))
        done = terminated or truncated
    env.close()


def plain_steps_per_s(steps: int) -> float:
    """The reference's loop: numpy buffer, nn.Module TD3, one update per step after `steps` random ones."""
    import gymnasium as gym
    import torch

    from plain_td3 import NumpyBuffer, PlainTD3

    env = gym.make(ENV)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent, buffer, rng = (
        PlainTD3(obs_dim, act_dim),
        NumpyBuffer(obs_dim, act_dim, 1_000_000),
        np.random.default_rng(0),
    )
    act = lambda o: agent.actor(torch.as_tensor(o, dtype=torch.float32)[None])[0].detach().numpy()
    obs, _ = env.reset(seed=0)
    for t in range(2 * steps):
        if t == steps:
            start = time.perf_counter()
            evaluation_episode(ENV, act)
        if t < steps:
            action = rng.uniform(-1, 1, act_dim).astype(np.float32)
        else:
            action = (act(obs) + rng.normal(0, 0.1, act_dim)).clip(-1, 1).astype(np.float32)
        obs2, reward, terminated, truncated, _ = env.step(action)
        buffer.add(obs, action, reward, 0.0 if terminated else 1.0, obs2)
        obs = env.reset()[0] if terminated or truncated else obs2
        if t >= steps:
            agent.train_on(buffer.sample(100))
    return steps / (time.perf_counter() - start)


def sb3_steps_per_s(steps: int) -> float:
    """stable-baselines3's TD3 with Table 1's settings, timed by a callback over the steps after learning starts."""
    import gymnasium as gym
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    class Timer(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == steps:
                self.start = time.perf_counter()
                evaluation_episode(ENV, lambda o: self.model.predict(o, deterministic=True)[0])
            return True

    env = gym.make(ENV)
    n = env.action_space.shape[0]
    model = TD3("MlpPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, learning_starts=steps, batch_size=100,
                tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, policy_delay=2, target_policy_noise=0.2,
                target_noise_clip=0.5, action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)),
                policy_kwargs=dict(net_arch=[400, 300]), device="cpu", seed=0)  # fmt: skip
    timer = Timer()
    model.learn(total_timesteps=2 * steps, callback=timer)
    return steps / (time.perf_counter() - timer.start)


def one(kind: str, steps: int) -> None:
    """This process times one contender (the child's side of --one) and prints its steps/s."""
    import torch

    torch.set_num_threads(1)  # AntBulletEnv-v0 is registered already: td3_ant's import registers it
    print({"plain": plain_steps_per_s, "sb3": sb3_steps_per_s}[kind](steps))


def timed(how, steps: int) -> float:
    """One contender's steps/s: a td3_ant.py command (script and flags), or this file's --one `how`."""
    if isinstance(how, list):
        return td3_ant_steps_per_s(how, steps)
    done = subprocess.run([sys.executable, __file__, "--one", how, "--steps", str(steps)],
                          capture_output=True, text=True)  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"the {how} contender exited {done.returncode}: {last(done.stderr)}")
    return float(last(done.stdout))


def main() -> int:
    parser = usage_in_one_line(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]), "peers.py")
    whole = lambda t: td3_ant.parse_number(t, True)
    parser.add_argument("--steps", type=whole, default=3000,
                        help="random steps, then as many timed learning steps (default: 3000)")  # fmt: skip
    parser.add_argument("--reps", type=whole, default=3, help="interleaved reps")
    parser.add_argument("--only", nargs="+", choices=range(1, len(CONTENDERS) + 1), type=int, metavar="K",
                        help="time only these contenders, by number: " + ", ".join(
                            f"{k} {name}" for k, name in enumerate(CONTENDERS, 1)) + " (1 is always timed)")  # fmt: skip
    parser.add_argument(
        "--old",
        metavar="SCRIPT",
        help="also time this td3_ant.py, an older copy, in every rep (whatever --only says)",
    )
    parser.add_argument(
        "--old_numerics",
        default="portable",
        choices=["portable", "portable-v1", "native"],
        help="--old's --numerics (default: portable; portable-v1 where that script has it)",
    )
    parser.add_argument("--one", choices=["plain", "sb3"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        return one(args.one, args.steps)
    if args.old and not os.path.isfile(args.old):
        parser.error(f"--old {args.old}: no such file")
    chosen = {1, *(args.only or range(1, len(CONTENDERS) + 1))}
    contenders = {name: how for k, (name, how) in enumerate(CONTENDERS.items(), 1) if k in chosen}
    if args.old:
        contenders.update([old_contender(args.old, args.old_numerics)])
    cpu = cpu_label(td3_ant.machine_facts()["cpu"])
    print(f"{cpu}; {args.reps} reps of {args.steps} learning steps, one thread")
    rates = {name: [] for name in contenders}
    try:
        for rep in range(args.reps):
            for name, how in contenders.items():
                rates[name].append(timed(how, args.steps))
                print(f"rep {rep + 1}: {name} {rates[name][-1]:.1f} steps/s", flush=True)
    except RuntimeError as e:
        sys.stderr.write(f"peers.py: error: {e}\n")
        return 1
    ours = np.array(rates["td3_ant.py"])
    for name, values in rates.items():
        per_rep = ours / np.array(values)
        print(f"{name}: {np.median(values):.1f} steps/s (median of {', '.join(f'{v:.1f}' for v in values)}); "
              f"td3_ant.py / this: {np.median(per_rep):.2f}x "
              f"(median of the reps' {', '.join(f'{r:.2f}' for r in per_rep)})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
