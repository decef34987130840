#!/usr/bin/env python3
"""Twin-Delayed DDPG (TD3) on pybullet's AntBulletEnv-v0, in one file, with the paper's Table 1.

    python td3_ant.py --seed 0              # the paper's experiment: 5e5 steps on AntBulletEnv-v0
    python td3_ant.py --seed 0 --resume     # continue it after a stop or a kill, bit for bit
    python tools/verify.py results/runs/td3_seed0 --until 20000   # make a recorded run again and compare

Start reading at `Config`: the algorithm reads top to bottom down to `train`, Algorithm 1; below `# ===
machinery`, what stores, evaluates, logs and checkpoints a run. It runs copied alone (torch, numpy,
gymnasium, pybullet_envs_gymnasium; tensorboard for --tensorboard)."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import errno
import fcntl
import hashlib
import importlib.util
import io
import json
import math
import os
import pathlib
import pickle
import platform
import re
import signal
import sys
import time
import warnings
from collections import namedtuple

# ============================================================================ numerics
# MKL, torch, numpy, oneDNN and OpenBLAS pick their kernels by CPU as they load. --numerics portable
# (portable-v2) holds each to one choice and `linear` reshapes the products that still differ, so that a run's
# log is the same on Intel and AMD x86-64 CPUs with AVX2 and FMA (docs/algorithm.md#reproducibility).
PORTABLE = {
    "MKL_CBWR": "AVX2,STRICT",  # MKL's strict AVX2 branch on Intel gives AMD's bits for all but skinny products
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own kernels: sums and means, randn, tanh, Adam
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's AVX-512 loops (the envs' sin, cos)
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # oneDNN, behind some of torch's products
    "OPENBLAS_CORETYPE": "Haswell",  # numpy's OpenBLAS (np.linalg.norm in the envs' rewards)
}

numerics_of = lambda environ: (  # the numerics numpy and torch load with under `environ`
    "portable-v2" if all(environ.get(k) == v for k, v in PORTABLE.items())
    else "native" if not any(k in environ for k in PORTABLE) else "mixed"
)  # fmt: skip
if __name__ == "__main__" and not re.search(r"--(numerics|precision|resume)\b", " ".join(sys.argv)):
    os.environ.update(PORTABLE)  # the default, set here; other numerics start again (`restart_with_numerics`)
NUMERICS_LOADED = numerics_of(os.environ)
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

warnings.filterwarnings("ignore", module="gymnasium")  # its env checker's noise drowns the log


# ============================================================================ config
PRESETS = {  # --policy: what policy_noise, policy_freq and twin are when not given
    "TD3": dict(twin=True, policy_noise=0.2, policy_freq=2),
    "DDPG": dict(twin=False, policy_noise=0.0, policy_freq=1),
}


def flag(default, doc, **kw):
    """A Config field and its command-line flag: `doc` is its --help (`config_parser`)."""
    return dataclasses.field(default=default, metadata={"help": doc, **kw})


@dataclasses.dataclass
class Config:
    """Every knob of a run, valid as made: `Config()` is the paper's Table 1 TD3 (TD3's paper where Table 1
    is silent), `Config(policy="DDPG")` the DDPG-style preset; explicit values win over the preset."""

    env: str = flag("AntBulletEnv-v0", "gymnasium id of the environment (any Box action space)")
    seed: int = flag(0, "random seed of torch, numpy and the environments, 0 to 2**31 - 1")
    start_timesteps: int = flag(10_000, "steps of uniform random actions before learning starts")
    eval_freq: int = flag(5_000, "evaluate the deterministic policy every this many steps")
    max_timesteps: int = flag(500_000, "total environment steps of the run")
    save_model: bool = flag(True, "write the actor/critic weights under models/ at every evaluation")
    expl_noise: float = flag(0.1, "std of the Gaussian exploration noise, times max_action")
    batch_size: int = flag(100, "transitions per update")
    discount: float = flag(0.99, "discount factor gamma")
    tau: float = flag(0.005, "target network update rate (Polyak averaging)")
    policy_noise: float = flag(None, "std of the target policy smoothing noise, times max_action (TD3: 0.2)")
    noise_clip: float = flag(0.5, "clip of the target policy smoothing noise, times max_action")
    policy_freq: int = flag(None, "delayed policy updates: actor and targets every this many critic updates")
    twin: bool = flag(None, "twin critics, the target takes their minimum (TD3: on; --no-twin: one critic)")
    buffer_size: int = flag(1_000_000, "replay buffer capacity (the paper's STEP 1 says 20000, TD3 1e6)")
    lr: float = flag(1e-3, "Adam learning rate of actor and critics")
    eval_episodes: int = flag(10, "episodes per evaluation")
    policy: str = flag("TD3", "TD3, or DDPG (one critic, policy_noise 0, policy_freq 1)", choices=PRESETS)
    hidden: tuple = flag((400, 300), "hidden layer sizes of actor and critics", metavar=("H1", "H2"))
    precision: str = flag("fp32", "fp32, or bf16 for the middle layers' products", choices=["fp32", "bf16"])
    numerics: str = flag(None, "portable (portable-v2): the same log on Intel and AMD x86-64 CPUs with AVX2 "
                         "and FMA; native: each CPU's own kernels (default: portable; native for bf16)",
                         choices=("portable", "portable-v2", "native"))  # fmt: skip
    # runtime options: where and how a run goes; a resume takes them anew (but load_model, its start)
    out: str = flag(".", "folder of the run: results/, models/ and checkpoints/ go under it", runtime=True)
    resume: bool = flag(False, "continue the run under --out from its latest checkpoint", runtime=True)
    threads: int = flag(1, "torch CPU threads, 1 to the CPU count (a log repeats per count)", runtime=True)
    load_model: str = flag("", "start from saved weights: a models/ file prefix, or 'default'", runtime=True)
    tensorboard: bool = flag(False, "also write TensorBoard events under <out>/tensorboard/", runtime=True)

    def __post_init__(self):
        if self.policy not in PRESETS:
            raise UsageError(f"--policy must be one of {', '.join(PRESETS)}, got {self.policy!r}")
        for name, value in PRESETS[self.policy].items():
            if getattr(self, name) is None:
                setattr(self, name, value)
        self.hidden = tuple(self.hidden)
        if self.numerics is None:  # bfloat16 products are each CPU's own: portable holds for fp32
            self.numerics = "native" if self.precision == "bf16" else "portable"
        self.numerics = numerics_named(self.numerics)  # recorded by version: portable-v2
        for message in (message for holds, message in RANGES if not holds(self)):
            raise UsageError(message.format(c=self))


POSITIVE = (
    "start_timesteps eval_freq max_timesteps batch_size buffer_size eval_episodes policy_freq lr threads"
)
NONNEG = "seed expl_noise policy_noise noise_clip"
RANGES = [  # (holds, message formatted with c=the config): the first that fails is the error
    *((lambda c, n=n: getattr(c, n) > 0, f"--{n} must be positive, got {{c.{n}}}") for n in POSITIVE.split()),
    *((lambda c, n=n: getattr(c, n) >= 0, f"--{n} must be >= 0, got {{c.{n}}}") for n in NONNEG.split()),
    (lambda c: c.start_timesteps <= c.max_timesteps,
     "--start_timesteps ({c.start_timesteps}) exceeds --max_timesteps ({c.max_timesteps})"),
    (lambda c: c.batch_size <= c.buffer_size,
     "--batch_size ({c.batch_size}) exceeds --buffer_size ({c.buffer_size})"),
    (lambda c: 0 < c.tau <= 1, "--tau must be in (0, 1], got {c.tau}"),
    (lambda c: 0 <= c.discount <= 1, "--discount must be in [0, 1], got {c.discount}"),
    (lambda c: 0 < min(c.hidden) <= max(c.hidden) <= 100_000, "--hidden must be 1..100000, got {c.hidden}"),
    (lambda c: c.seed < 2**31, "--seed must be 0 to 2**31 - 1, got {c.seed}"),
    (lambda c: c.numerics in ("portable-v2", "native"), "--numerics must be portable, portable-v2 or native, got {c.numerics!r}"),
    (lambda c: c.numerics == "native" or c.precision == "fp32",
     "--numerics portable is for fp32 (bfloat16 products run on each CPU's own kernels): use --numerics native"),
]  # fmt: skip


# ============================================================================ replay buffer
Batch = namedtuple("Batch", "s a r not_done s2")  # transitions, in the order the buffer stores them


row_width = lambda obs_dim, act_dim: 2 * obs_dim + act_dim + 2  # floats per row: [s | a | r | not_done | s']


class ReplayBuffer:
    """A preallocated ring of transitions, one row per step laid out as [s | a | r | not_done | s'].
    Transition k (0-based, ever added) is row k % capacity."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device: torch.device):
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.width = row_width(obs_dim, act_dim)
        self.rows = torch.zeros((capacity, self.width), dtype=torch.float32, device=device)
        self.count = 0
        self._staging = np.empty(self.width, dtype=np.float32)

    @property
    def size(self) -> int:
        return min(self.count, self.capacity)

    def add(self, s, a, r: float, not_done: float, s2) -> None:
        o, n = self.obs_dim, self.act_dim
        row = self._staging
        row[:o], row[o : o + n], row[o + n], row[o + n + 1], row[o + n + 2 :] = s, a, r, not_done, s2
        self.rows[self.count % self.capacity].copy_(torch.from_numpy(row))
        self.count += 1

    def split(self, rows: torch.Tensor) -> Batch:
        """Column views of rows."""
        o, n = self.obs_dim, self.act_dim
        return Batch(rows[:, :o], rows[:, o : o + n], rows[:, o + n : o + n + 1], rows[:, o + n + 1 : o + n + 2],
                     rows[:, o + n + 2 :])  # fmt: skip

    def sample(self, batch_size: int) -> Batch:
        """Uniform with replacement over the filled rows."""
        idx = torch.randint(0, self.size, (batch_size,), device=self.rows.device)
        return self.split(self.rows.index_select(0, idx))


# ============================================================================ networks
ACTOR = ("l1", "l2", "l3")  # the TD3 author's nn.Linear names: input, middle and output layer
CRITICS = (("l1", "l2", "l3"), ("l4", "l5", "l6"))  # Q1 and Q2, one network file as the TD3 author's Critic
MIDDLE = {ACTOR[1], *(q[1] for q in CRITICS)}  # the 400 x 300 products, most of the work


class FlatParams:
    """A network's parameters as leaf views into one flat tensor, and their gradients into another: Adam
    steps a whole network in one fused kernel, and a Polyak average is one lerp_."""

    def __init__(self, tensors: dict[str, torch.Tensor], trainable: bool = True):
        self.shapes = {k: tuple(v.shape) for k, v in tensors.items()}
        self.flat = torch.cat([v.detach().reshape(-1) for v in tensors.values()])
        self.grad = torch.zeros_like(self.flat) if trainable else None
        self.flat.grad = self.grad
        self.p = views(self.flat, self.shapes)
        if trainable:
            for (name, view), grad in zip(self.p.items(), views(self.grad, self.shapes).values()):
                self.p[name] = torch.nn.Parameter(view)  # shares the flat storage
                self.p[name].grad = grad

    def frozen_copy(self) -> FlatParams:
        return FlatParams({k: v.detach().clone() for k, v in self.p.items()}, trainable=False)

    @torch.no_grad()
    def lerp_(self, source: FlatParams, weight: float) -> None:
        """self <- weight * source + (1 - weight) * self, every parameter at once."""
        self.flat.lerp_(source.flat, weight)


def views(flat: torch.Tensor, shapes: dict) -> dict[str, torch.Tensor]:
    offsets = np.cumsum([0] + [math.prod(s) for s in shapes.values()])
    return {name: flat[offsets[i] : offsets[i + 1]].view(s) for i, (name, s) in enumerate(shapes.items())}


def init_mlp(sizes: tuple, names: tuple, device) -> dict[str, torch.Tensor]:
    """Layers `names` of the given sizes, drawn as nn.Linear draws them."""
    out = {}
    for name, fan_in, fan_out in zip(names, sizes, sizes[1:]):
        layer = torch.nn.Linear(fan_in, fan_out, device=device)
        out[f"{name}.weight"], out[f"{name}.bias"] = layer.weight.detach(), layer.bias.detach()
    return out


# MKL computes skinny products (few input rows, or few outputs) with other kernels on AMD than on Intel CPUs.
# Under --numerics portable-v2 a product with one row or one output is a broadcast multiply and a row sum,
# torch's own kernels; other products are padded with zeros to at least PAD rows and outputs, where MKL's
# kernels agree, and the padding is dropped (a zero changes no kept value).
VENDOR_NEUTRAL = NUMERICS_LOADED == "portable-v2"
PAD = 16


def linear(p: dict, name: str, x: torch.Tensor) -> torch.Tensor:
    w, b = p[name + ".weight"], p[name + ".bias"]
    rows, outputs = x.shape[0], w.shape[0]
    if not VENDOR_NEUTRAL or min(rows, outputs) >= PAD or x.dtype != torch.float32:  # bf16: native only
        return F.linear(x, w, b)
    if min(rows, outputs) == 1:
        return (x.unsqueeze(-2) * w).sum(-1) + b
    x = F.pad(x, (0, 0, 0, PAD - rows)) if rows < PAD else x
    if outputs < PAD:
        w, b = F.pad(w, (0, 0, 0, PAD - outputs)), F.pad(b, (0, PAD - outputs))
    return F.linear(x, w, b)[:rows, :outputs]


def mlp(p: dict, x: torch.Tensor, names: tuple) -> torch.Tensor:
    """input -> ReLU -> middle -> ReLU -> output; the middle product in its weight's dtype: fp32, or bfloat16
    under --precision bf16 (`in_precision`)."""
    first, middle, last = names
    h = F.relu(linear(p, first, x))
    h = F.relu(linear(p, middle, h.to(p[middle + ".weight"].dtype))).float()
    return linear(p, last, h)


def actor_forward(p: dict, s: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """state -> 400 -> ReLU -> 300 -> ReLU -> action_dim -> tanh, scaled to the action bounds."""
    return torch.addcmul(shift, torch.tanh(mlp(p, s, ACTOR)), scale)


def critic_forward(p: dict, sa: torch.Tensor, c: int = 0) -> torch.Tensor:
    """Critic c on (state, action) concatenated at the first layer: 400 -> ReLU -> 300 -> ReLU -> 1."""
    return mlp(p, sa, CRITICS[c])


def in_precision(p: dict, dtype: torch.dtype) -> dict:
    """The parameters as the products use them: for bf16, the middle layers cast per use (differentiably).
    The first layers stay fp32 (a few dozen inputs deep, no faster in bfloat16), and so do the last: Q values
    of several hundred need more than bfloat16's 8-bit mantissa (steps of 2 at Q = 300)."""
    if dtype == torch.float32:
        return p
    return {k: v.to(dtype) if k.split(".")[0] in MIDDLE else v for k, v in p.items()}


# ============================================================================ TD3
class TD3:
    """Actor, twin critics, their targets and Adam optimizers; `update` is the paper's Algorithm 1."""

    def __init__(self, obs_dim: int, act_dim: int, low, high, cfg: Config, device: torch.device):
        self.cfg, self.device = cfg, device
        self.dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[cfg.precision]  # of the products
        self.low, self.high = (torch.as_tensor(b, dtype=torch.float32, device=device) for b in (low, high))
        self.scale, self.shift = (self.high - self.low) / 2, (self.high + self.low) / 2
        self.policy_noise = self.scale * cfg.policy_noise  # absolute, per action dimension
        self.noise_clip = self.scale * cfg.noise_clip
        self.n_critics = 2 if cfg.twin else 1
        self.actor = FlatParams(init_mlp((obs_dim, *cfg.hidden, act_dim), ACTOR, device))
        critics = [
            init_mlp((obs_dim + act_dim, *cfg.hidden, 1), q, device) for q in CRITICS[: self.n_critics]
        ]
        self.critic = FlatParams({k: v for q in critics for k, v in q.items()})
        self.actor_target, self.critic_target = self.actor.frozen_copy(), self.critic.frozen_copy()
        fused = device.type in ("cpu", "cuda")  # one Adam kernel per network
        self.actor_opt = torch.optim.Adam([self.actor.flat], lr=cfg.lr, fused=fused)
        self.critic_opt = torch.optim.Adam([self.critic.flat], lr=cfg.lr, fused=fused)
        self.updates = 0

    def cast(self, params: FlatParams) -> dict:
        """A network's parameters in the precision of the products."""
        return in_precision(params.p, self.dtype)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        s = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        return actor_forward(self.cast(self.actor), s, self.scale, self.shift)[0].cpu().numpy()

    @torch.no_grad()
    def target_action(self, s2: torch.Tensor) -> torch.Tensor:
        """Target policy smoothing: a~ = actor_target(s') + clip(N(0, policy_noise), -c, c), within bounds."""
        noise = torch.randn_like(s2[:, : self.low.shape[0]]) * self.policy_noise
        noise = torch.max(torch.min(noise, self.noise_clip), -self.noise_clip)
        a2 = actor_forward(self.cast(self.actor_target), s2, self.scale, self.shift) + noise
        return torch.max(torch.min(a2, self.high), self.low)

    @torch.no_grad()
    def td_target(self, r: torch.Tensor, not_done: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        """y = r + discount * not_done * min_i Q_i'(s', a~): clipped double Q-learning."""
        sa2 = torch.cat((s2, self.target_action(s2)), 1)
        critic_target = self.cast(self.critic_target)
        q_next = critic_forward(critic_target, sa2, 0)
        for c in range(1, self.n_critics):
            q_next = torch.min(q_next, critic_forward(critic_target, sa2, c))
        return r + self.cfg.discount * not_done * q_next

    def update(self, batch: Batch):
        """One critic step; every policy_freq-th call also one actor step and the Polyak averages.
        Returns (critic_loss, actor_loss or None, mean Q1(s, a)) as 0-d tensors, not synced to the host."""
        # critics: minimise sum_i MSE(Q_i(s, a), y) against the one target y
        y = self.td_target(batch.r, batch.not_done, batch.s2)
        critic, sa = self.cast(self.critic), torch.cat((batch.s, batch.a), 1)
        q = [critic_forward(critic, sa, c) for c in range(self.n_critics)]
        critic_loss = sum(F.mse_loss(q_c, y) for q_c in q)
        self.critic.grad.zero_()
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        actor_loss = None
        if self.updates % self.cfg.policy_freq == 0:
            # delayed policy update: the actor maximises Q1(s, actor(s))
            pi = actor_forward(self.cast(self.actor), batch.s, self.scale, self.shift)
            actor_loss = -critic_forward(self.cast(self.critic), torch.cat((batch.s, pi), 1), 0).mean()
            self.actor.grad.zero_()
            actor_loss.backward(inputs=list(self.actor.p.values()))  # no weight gradients through the critic
            self.actor_opt.step()
            # the targets follow slowly: theta' <- tau * theta + (1 - tau) * theta'
            self.critic_target.lerp_(self.critic, self.cfg.tau)
            self.actor_target.lerp_(self.actor, self.cfg.tau)
            actor_loss = actor_loss.detach()
        return critic_loss.detach(), actor_loss, q[0].detach().mean()


# ============================================================================ training loop
def train(run: Run) -> None:
    """Algorithm 1. `run` holds agent, buffer, env, counters and RNG; its methods log, evaluate, save."""
    cfg, agent, buffer, rng = run.cfg, run.agent, run.buffer, run.rng
    low, high = run.low, run.high
    run.new_episode(rebuild_env=True)  # a run, or a resume, starts at an episode's start in a fresh env
    while run.t < cfg.max_timesteps:
        run.stop_if_asked()  # a SIGINT or SIGTERM ends the run here; --resume goes on from its last checkpoint
        # select an action: uniform at random for start_timesteps steps, then actor(s) + N(0, expl_noise)
        if run.t < cfg.start_timesteps:
            action = rng.uniform(low, high).astype(np.float32)
        else:
            action = run.finite_action(agent.act(run.obs))
            noise = rng.normal(0.0, cfg.expl_noise * (high - low) / 2)
            action = (action + noise).clip(low, high).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = run.env.step(action)
        # store (s, a, r, not_done, s'); a time-limit end is not a real end: bootstrap through it
        buffer.add(run.obs, action, reward, 0.0 if terminated else 1.0, next_obs)
        run.obs = next_obs
        run.episode_reward += float(reward)
        run.t += 1
        # once learning has started, one TD3 update per environment step
        if run.t > cfg.start_timesteps:
            run.stats.record(*agent.update(buffer.sample(cfg.batch_size)))
        if terminated or truncated:
            run.episode_num += 1
            run.log_episode()
        # evaluate the deterministic policy every eval_freq steps; checkpoint at the next episode end
        if run.t % cfg.eval_freq == 0:
            run.evaluate()
        if terminated or truncated:
            run.next_episode()


# === machinery ==============================================================================
# What stores, evaluates, logs and checkpoints a run. Its one part in the numbers: a fresh env after each
# checkpoint (`Run.new_episode`), so that a resumed run goes on exactly as the uninterrupted one.
NUMERICS_SETS = {"portable-v2": PORTABLE, "native": {}}  # native: each library's own kernels for this CPU
numerics_named = lambda name: "portable-v2" if name == "portable" else name  # as runs record it


def numerics_env(numerics: str, environ) -> dict:
    """`environ` with the variables of a numerics set, and without the others."""
    return {k: v for k, v in environ.items() if k not in PORTABLE} | NUMERICS_SETS[numerics_named(numerics)]


class UsageError(ValueError):  # bad input, refused before anything is written: one line on stderr, exit 2
    pass


class ExitError(Exception):  # ends the program: `td3_ant.py: <label>: <message>` on stderr, exit `code`
    code, label = 1, "error"


class DivergedError(ExitError):  # a loss or an action went non-finite: the last good checkpoint is kept
    code, label = 3, "diverged"


class Stopped(BaseException):  # SIGINT or SIGTERM (its number): exit 128 + it; no `except Exception` takes it
    pass


def error_line(e: BaseException) -> str:
    """An exception as one line: its type and the first line of its message."""
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:200]}" if text else type(e).__name__


def save_models(agent: TD3, prefix: str) -> None:
    """The TD3 author's layout: <prefix>_actor.pth, _critic.pth (nn.Linear names) and both optimizers."""
    for name in ("actor", "critic"):
        weights = {k: v.detach().cpu().clone() for k, v in getattr(agent, name).p.items()}
        for obj, suffix in ((weights, ""), (getattr(agent, name + "_opt").state_dict(), "_optimizer")):
            atomic_write(f"{prefix}_{name}{suffix}.pth", saved_by(obj))


def load_models(agent: TD3, prefix: str) -> None:
    """The actor, critics and optimizers where present (targets copy them); ValueError names a bad file."""
    if not os.path.isfile(prefix + "_actor.pth"):
        raise ValueError(f"no actor file {prefix}_actor.pth")
    for name in ("actor", "critic"):
        path, net = f"{prefix}_{name}.pth", getattr(agent, name)
        if os.path.isfile(path):
            tensors = load_file(path)
            if not isinstance(tensors, dict) or set(tensors) != set(net.shapes):
                raise ValueError(f"{path} does not hold this network's parameters")
            for k, v in ((k, v) for k, v in tensors.items() if getattr(v, "shape", None) != net.shapes[k]):
                raise ValueError(
                    f"{path}: {k} has shape {tuple(getattr(v, 'shape', ()))}, this env needs {net.shapes[k]}"
                )
            net.flat.detach().copy_(torch.cat([tensors[k].reshape(-1) for k in net.shapes]))
        if os.path.isfile(path := f"{prefix}_{name}_optimizer.pth"):
            try:
                getattr(agent, name + "_opt").load_state_dict(load_file(path))
            except (KeyError, RuntimeError, TypeError, ValueError) as e:
                raise ValueError(f"{path} does not fit ({error_line(e)})") from None
    agent.actor_target.flat.copy_(agent.actor.flat)
    agent.critic_target.flat.copy_(agent.critic.flat)


def load_file(path: str):
    """A torch file, read without running any code (weights_only). Raises ValueError naming the file."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, corrupted, not a torch file, or a pickle that would call code
        if isinstance(e, pickle.UnpicklingError) and "GLOBAL" in str(e):
            raise ValueError(f"{path} is not a weights-only file (loading it would run code)") from None
        raise ValueError(f"cannot read {path} ({error_line(e)[:160]})") from None


# ---------------------------------------------------------------------------- environments, evaluation
@contextlib.contextmanager
def c_output_silenced(fd: int):
    """pybullet's C code prints to fd 1 and 2 (on each connect, on import): keep it out of log and errors."""
    sys.stdout.flush(), sys.stderr.flush()
    saved, devnull = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    try:
        yield os.dup2(devnull, fd)
    finally:
        sys.stdout.flush(), sys.stderr.flush()
        os.dup2(saved, fd), os.close(saved), os.close(devnull)


def make_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    """A fresh environment. Unknown ids and non-Box action spaces are usage errors."""
    if env_id not in gym.registry:
        close = ", ".join(difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6))
        raise UsageError(f"unknown --env {env_id!r}" + (close and f"; did you mean {close}?"))
    try:
        env = gym.make(env_id, **({"render_mode": render_mode} if render_mode else {}))
    except gym.error.Error as e:  # registered, but its package is missing (MuJoCo's Hopper-v5, Box2D's)
        raise UsageError(f"--env {env_id}: {error_line(e)}") from None
    if not isinstance(space := env.action_space, gym.spaces.Box):
        env.close()
        raise UsageError(f"--env {env_id}: needs a continuous (Box) action space, not {type(space).__name__}")
    return env


def env_dims(env_id: str) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(observation size, action size, action low, action high) of an env, made once to look."""
    (probe := make_env(env_id)).close()
    obs, act = probe.observation_space, probe.action_space
    return math.prod(obs.shape), math.prod(act.shape), act.low.astype(np.float32), act.high.astype(np.float32)


def fresh_env(env_id: str, seed: int, render_mode: str | None = None) -> tuple[gym.Env, np.ndarray]:
    """A new env and its first observation after reset(seed): identical in any process."""
    env = make_env(env_id, render_mode)
    with c_output_silenced(1):
        obs, _ = env.reset(seed=seed)
    return env, obs


def evaluate(actor_flat, shapes, env_id, seed, episodes, precision="fp32", on_step=None, stop=None) -> float:
    """Mean return of the deterministic actor over `episodes` episodes of a fresh env seeded seed + 100.
    `on_step(env, steps)` (tools/watch.py's video) runs before each step, True ends it; `stop()` raises to."""
    actor = in_precision(views(actor_flat, shapes), torch.bfloat16 if precision == "bf16" else torch.float32)
    env, obs = fresh_env(env_id, seed + 100, render_mode="rgb_array" if on_step else None)
    low, high = torch.as_tensor(np.stack((env.action_space.low, env.action_space.high)), dtype=torch.float32)
    total = 0.0
    try:
        with torch.no_grad():
            for ep in range(episodes):
                obs, done, steps = obs if ep == 0 else env.reset()[0], False, 0
                while not done and not (on_step and on_step(env, steps)):
                    _ = stop and stop()
                    s = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
                    action = actor_forward(actor, s, (high - low) / 2, (high + low) / 2)[0].numpy()
                    obs, reward, terminated, truncated, _ = env.step(action)
                    total, done, steps = total + float(reward), terminated or truncated, steps + 1
    finally:  # a stop inside it ends it: its env goes too
        env.close()
    return total / episodes


# ---------------------------------------------------------------------------- what a run reports
Means = namedtuple("Means", "critic_loss actor_loss q_mean")  # of an interval's updates; None: no update
Evaluation = namedtuple("Evaluation", "timesteps avg_reward wall_seconds")  # a row of the CSV
TrainRow = namedtuple("TrainRow", "timesteps critic_loss actor_loss q_mean steps_per_s")  # of the train CSV
TB_TAGS = ("eval/avg_reward", "losses/critic", "losses/actor", "q/mean", "perf/steps_per_s")


class TrainStats:
    """Sums of critic loss, actor loss, mean Q1(s, a), actor steps and updates (SUMS) per evaluation interval,
    on the device: added per update, read and checked once per evaluation (a divergence is named by its steps)."""

    SUMS = ("critic_loss", "actor_loss", "q_mean", "actor_steps", "updates")

    def __init__(self, device: torch.device, kept_note: str):
        self.sums, self.kept_note = torch.zeros(len(self.SUMS), device=device), kept_note
        self.checked_to = 0  # the last step whose sums were found finite
        self.zero, self.one = torch.zeros((), device=device), torch.ones((), device=device)

    def record(self, critic_loss, actor_loss, q_mean) -> None:
        actor, stepped = (self.zero, self.zero) if actor_loss is None else (actor_loss, self.one)
        self.sums.add_(torch.stack((critic_loss, actor, q_mean, stepped, self.one)))

    def check(self, t: int) -> None:
        finite = dict(zip(self.SUMS, torch.isfinite(self.sums).tolist()))
        if not all(finite.values()):
            loss = "critic" if not finite["critic_loss"] else "actor"
            raise DivergedError(f"non-finite {loss} loss in steps {self.checked_to + 1}-{t}{self.kept_note}")
        self.checked_to = t

    def interval(self, t: int) -> Means:
        """The means over the updates since the last call."""
        self.check(t)
        critic, actor, q, actor_steps, n = self.sums.tolist()  # as SUMS names them
        self.sums.zero_()
        return Means(critic / n if n else None, actor / actor_steps if actor_steps else None, q / n if n else None)  # fmt: skip


def hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def progress_line(step: int, total: int, wall: float, rate: float | None, means: tuple) -> str:
    """The log's line after each evaluation: steps, wall time, speed, ETA and the interval's means."""
    line = f"Progress: {step}/{total} steps ({100 * step / total:.1f}%) | elapsed {hms(wall)}"
    line += f" | {rate or 0:.0f} steps/s | " + (f"ETA {hms((total - step) / rate)}" if rate else "ETA ?")
    return line + "".join(f" | {k} {v:.2f}" for k, v in zip(("critic loss", "actor loss", "Q"), means) if v is not None)  # fmt: skip


# ---------------------------------------------------------------------------- the machine a run is on
NUMBER_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16")  # the CPU flags that change numbers


def machine_facts(cpuinfo: str = "/proc/cpuinfo") -> dict:
    """What a run's numbers depend on besides config and threads, as the record's fields: the CPU (its ids
    None where a virtual machine hides them), the libraries, the script."""
    info, number = {}, lambda key: int(info[key]) if info.get(key, "").isdigit() else None
    with contextlib.suppress(OSError), open(cpuinfo) as f:  # the first processor's fields
        info |= {k.strip(): v.strip() for k, _, v in (x.partition(":") for x in f.read().split("\n\n")[0].splitlines())}  # fmt: skip
    mkl = re.search(r"Math Kernel Library Version ([\d.]+)", torch.__config__.show())
    with open(__file__, "rb") as f:
        script = hashlib.sha256(f.read()).hexdigest()[:12]
    # fmt: off
    cpu = dict(vendor=info.get("vendor_id", "unknown"), model_name=info.get("model name", "unknown"),
               family=number("cpu family"), model=number("model"), stepping=number("stepping"),
               flags=[f for f in NUMBER_FLAGS if f in info.get("flags", "").split()],
               machine=platform.machine() or "unknown", torch_capability=torch.backends.cpu.get_cpu_capability())
    libraries = dict(torch=str(torch.__version__), mkl=mkl[1] if mkl else "none", numpy=np.__version__,
                     libc=" ".join(platform.libc_ver()).strip() or "unknown libc")
    # fmt: on
    return {"cpu": cpu, "libraries": libraries, "script_sha256": script}


def header_lines(facts: dict, cfg: Config) -> list[str]:
    """The log's first lines, written from the record's fields: the script, the CPU, the numerics, the config."""
    cpu, libs = facts["cpu"], facts["libraries"]
    ids = " ".join(f"{k} {cpu[k]}" for k in ("family", "model", "stepping") if cpu[k] is not None)
    held = " ".join(f"{k}={v.replace(' ', ',')}" for k, v in NUMERICS_SETS.get(NUMERICS_LOADED, {}).items())
    return [
        f"# td3_ant.py sha256:{facts['script_sha256']} {RunPaths(cfg).name}: torch {libs['torch']}",
        f"# cpu: {cpu['model_name']} ({cpu['vendor']} {ids or 'model unknown'}, {' '.join(cpu['flags'])});"
        f" torch CPU capability {cpu['torch_capability']}",
        f"# numerics: {NUMERICS_LOADED}" + (f" ({held})" if held else "")
        + f"; torch {libs['torch']}, MKL {libs['mkl']}, numpy {libs['numpy']}, {libs['libc']}",
        "# " + " ".join(f"{k}={v}" for k, v in dataclasses.asdict(cfg).items() if k != "resume"),
    ]  # fmt: skip


def memory_free(proc: str = "/proc", cgroups: str = "/sys/fs/cgroup") -> int | None:
    """Bytes this process can have: the least of MemAvailable and, up its cgroup (v2: a container, a job),
    each memory.max less what is used and cannot be dropped; None where not known."""
    read, free = lambda *path: pathlib.Path(*path).read_text(), []
    with contextlib.suppress(OSError, ValueError, IndexError):
        free += [int(x.split()[1]) * 1024 for x in read(proc, "meminfo").splitlines() if x.startswith("MemAvailable:")]  # fmt: skip
        parts = [p for p in read(proc, "self", "cgroup").split("0::", 1)[1].split()[0].split("/") if p]
        for folder in (os.path.join(cgroups, *parts[:depth]) for depth in range(len(parts), -1, -1)):
            with contextlib.suppress(OSError):
                if (cap := read(folder, "memory.max").strip()) != "max":
                    cache = dict(x.split() for x in read(folder, "memory.stat").splitlines()).get("inactive_file", 0)  # fmt: skip
                    free.append(max(0, int(cap) - int(read(folder, "memory.current")) + int(cache)))
    return min(free, default=None)


def memory_refusal(cfg: Config, obs_dim: int, act_dim: int) -> str:
    """Why the replay buffer and the networks of `cfg` do not fit in this run's memory ("" if they do)."""
    params = lambda n_in, n_out: sum((a + 1) * b for a, b in zip((n_in, *cfg.hidden), (*cfg.hidden, n_out)))
    nets = 4 * 5 * (params(obs_dim, act_dim) + (2 if cfg.twin else 1) * params(obs_dim + act_dim, 1))
    replay = 4 * cfg.buffer_size * row_width(obs_dim, act_dim)  # bytes; nets: weights, grads, Adam, targets
    free, gb = memory_free(), lambda n: f"{n / 1e9:.3g} GB"
    for need, what in ((replay, f"--buffer_size {cfg.buffer_size} needs {{}} of replay memory"),
                       (nets, f"--hidden {' '.join(map(str, cfg.hidden))} needs {{}} for the networks"),
                       (replay + nets, "the replay buffer and the networks need {} together")):  # fmt: skip
        if free is not None and need > free:
            return f"{what.format(gb(need))}; this run can have {gb(free)}"
    return ""


# ---------------------------------------------------------------------------- files: atomic, locked
def atomic_write(path: str, write) -> None:
    """`write(file)` into a temp file beside `path`, fsync, rename: a kill leaves the old file or the new,
    never half. A refused write (a full disk) is an OSError naming `path`."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f), f.flush(), os.fsync(f.fileno())
        os.replace(tmp, path)
        fd = os.open(folder, os.O_RDONLY)  # the rename itself reaches the disk
        os.fsync(fd), os.close(fd)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror or str(e), path) from None
        raise


def saved_by(obj):
    """atomic_write's writer of torch.save(obj), made in memory first: a full disk is a plain write's OSError."""
    torch.save(obj, buf := io.BytesIO())
    return lambda f: f.write(buf.getvalue())


class RunPaths:
    """The files of one run (`cfg`'s policy, env, seed) under --out, laid out as the TD3 author's reference does."""

    def __init__(self, cfg):
        name, under = f"{cfg.policy}_{cfg.env}_{cfg.seed}", lambda *parts: os.path.join(cfg.out, *parts)
        self.name, self.model_prefix, self.tensorboard = name, under("models", name), under("tensorboard", name)  # fmt: skip
        self.csv, self.train_csv, self.npy, self.log, self.record = (
            under("results", name + x) for x in (".csv", "_train.csv", ".npy", ".log", ".json")
        )
        self.ckpt_dir, self.lock = under("checkpoints", name), under(f".td3_ant-{name}.lock")
        self.state, self.chunks = under("checkpoints", name, "state.pt"), under("checkpoints", name, "buffer")

    def chunk(self, start: int, stop: int) -> str:
        return os.path.join(self.chunks, f"{start:012d}-{stop:012d}.npy")


def take_lock(paths: RunPaths) -> int:
    """One writer per run: an exclusive flock, held until this process exits (a SIGKILL releases it too)."""
    fd = os.open(paths.lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise UsageError(f"the run {paths.name} under --out is in use by process {owner}") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


# ---------------------------------------------------------------------------- checkpoint and run record
CHECKPOINT_FORMAT, RECORD_FORMAT = "td3_ant-checkpoint-v4", "td3_ant-run-v2"
NETS = ("actor", "critic", "actor_target", "critic_target")  # each a FlatParams of the agent
RUN_STATE = ("t", "episode_num", "chunks", "machines")  # Run's attributes, saved as they are


def read_checkpoint(path: str) -> dict:
    try:
        saved = load_file(path)
    except ValueError as e:
        raise UsageError(f"--resume: {e}") from None
    if (found := isinstance(saved, dict) and saved.get("format")) != CHECKPOINT_FORMAT:
        raise UsageError(
            f"--resume: {path} is not a {CHECKPOINT_FORMAT} checkpoint (format: {found or None})"
        )
    return saved


def save_checkpoint(run: Run, status: str = "running") -> float:
    """Buffer rows added since the last save go to a new chunk file (a save costs what was added), then the
    state file is renamed into place, then chunks the ring has overwritten go; then the run record says
    `status`. Returns its seconds."""
    t0, buffer, paths, agent = time.perf_counter(), run.buffer, run.paths, run.agent
    run.stats.check(run.t)  # never save diverged weights
    _ = run.tensorboard and run.tensorboard.flush()  # what a resume keeps: it purges the steps after this
    os.makedirs(paths.chunks, exist_ok=True)
    if buffer.count > run.saved_count:
        start = max(run.saved_count, buffer.count - buffer.capacity)
        rows = buffer.rows[torch.arange(start, buffer.count) % buffer.capacity].cpu().numpy()
        atomic_write(paths.chunk(start, buffer.count), lambda f: np.save(f, rows))
        run.chunks.append((start, buffer.count))
    run.chunks = [c for c in run.chunks if c[1] > buffer.count - buffer.capacity]
    state = {
        "format": CHECKPOINT_FORMAT, "config": dataclasses.asdict(run.cfg),
        "rng": {"numpy": run.rng.bit_generator.state, "torch": torch.get_rng_state()},
        "updates": agent.updates, "buffer_count": buffer.count, "stats": [run.stats.sums, run.stats.checked_to],
        "agent": {name: getattr(agent, name).flat.detach().cpu().clone() for name in NETS}
        | {name + "_opt": getattr(agent, name + "_opt").state_dict() for name in ("actor", "critic")},
        "elapsed": run.elapsed(), "log_offset": run.log.tell(), "threads": torch.get_num_threads(),
        # plain tuples: a weights-only load refuses any class
        "history": [tuple(e) for e in run.history], "train_rows": [tuple(row) for row in run.train_rows],
    } | {name: getattr(run, name) for name in RUN_STATE}  # fmt: skip
    atomic_write(paths.state, saved_by(state))
    run.saved_count, run.saved_step = buffer.count, run.t
    for name in set(os.listdir(paths.chunks)) - {os.path.basename(paths.chunk(*c)) for c in run.chunks}:
        os.unlink(os.path.join(paths.chunks, name))
    write_record(run, status)
    return time.perf_counter() - t0


def restore(run: Run, saved: dict) -> None:
    """Everything the checkpoint holds, back into `run`. Damaged or incomplete: a UsageError."""
    try:
        for name in NETS:
            getattr(run.agent, name).flat.detach().copy_(saved["agent"][name])
        for name in ("actor_opt", "critic_opt"):
            getattr(run.agent, name).load_state_dict(saved["agent"][name])
        for name in RUN_STATE:
            setattr(run, name, saved[name])
        run.history = [Evaluation(*e) for e in saved["history"]]
        run.train_rows = [TrainRow(*row) for row in saved["train_rows"]]
        run.stats.sums.copy_(saved["stats"][0])
        run.stats.checked_to = saved["stats"][1]
        run.agent.updates, run.elapsed_before = saved["updates"], saved["elapsed"]
        run.rng.bit_generator.state = saved["rng"]["numpy"]
        torch.set_rng_state(saved["rng"]["torch"])
        buffer = run.buffer
        for start, stop in saved["chunks"]:
            rows = np.load(run.paths.chunk(start, stop))
            if rows.shape != (stop - start, buffer.width):
                raise ValueError(f"{run.paths.chunk(start, stop)} holds {rows.shape} rows")
            buffer.rows[torch.arange(start, stop) % buffer.capacity] = torch.from_numpy(rows).to(run.device)
        buffer.count = run.saved_count = saved["buffer_count"]
        run.saved_step = run.t
        run.resumed = dict(offset=saved["log_offset"], steps=saved["config"]["max_timesteps"], threads=saved["threads"])  # fmt: skip
    except Exception as e:
        raise UsageError(f"--resume: {run.paths.state} is damaged or incomplete ({error_line(e)})") from None


def write_record(run: Run, status: str, reason: str = "") -> None:
    """results/<run>.json, what tools read (the log is for people). status: running, finished, stopped or
    failed, `reason` saying why for the last two; `checkpoint`: the step --resume continues from."""
    last = run.history[-1] if run.history else None
    record = {
        "format": RECORD_FORMAT, "name": run.paths.name, "status": status, "reason": reason,
        "steps": run.t, "max_timesteps": run.cfg.max_timesteps, "evaluations": len(run.history),
        "last_evaluation": last and dict(last._asdict(), wall_seconds=round(last.wall_seconds, 3)), "checkpoint": run.saved_step,
        "steps_per_s": run.train_rows[-1].steps_per_s if run.train_rows else None,
        "elapsed": round(run.elapsed(), 3), "pid": os.getpid(), "resume_command": resume_command(run.cfg),
        "config": {k: v for k, v in dataclasses.asdict(run.cfg).items() if k != "resume"},
    } | run.facts | {"machines": run.machines}  # fmt: skip
    atomic_write(run.paths.record, lambda f: f.write(json.dumps(record, indent=1).encode() + b"\n"))


def resume_command(cfg: Config) -> str:
    """The command that continues the run: its folder and its name (--policy only where not TD3)."""
    named = [("out", cfg.out), ("env", cfg.env), ("seed", cfg.seed)] + [("policy", cfg.policy)] * (cfg.policy != "TD3")  # fmt: skip
    return " ".join(["python td3_ant.py", *(f"--{k} {v}" for k, v in named), "--resume"])


# ---------------------------------------------------------------------------- the run
class Run:
    """Everything a run is: a checkpoint captures it, a resume continues it exactly. `train` drives it."""

    def __init__(self, cfg: Config, device: torch.device):
        self.cfg, self.device, self.paths = cfg, device, RunPaths(cfg)
        self.obs_dim, self.act_dim, self.low, self.high = env_dims(cfg.env)
        if refusal := memory_refusal(cfg, self.obs_dim, self.act_dim):  # before allocating
            raise UsageError(refusal)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)  # exploration noise, random actions, episode seeds
        self.agent = TD3(self.obs_dim, self.act_dim, self.low, self.high, cfg, device)
        self.buffer = ReplayBuffer(self.obs_dim, self.act_dim, cfg.buffer_size, device)
        self.t = self.episode_num = 0  # environment steps done, episodes finished
        self.env, self.obs, self.episode_reward = None, None, 0.0
        self.stats = TrainStats(device, f"; the last good checkpoint is kept in {self.paths.ckpt_dir}")
        self.history: list[Evaluation] = []  # one per evaluation, as the CSV has them
        self.train_rows: list[TrainRow] = []  # one per evaluation, as the train CSV has them
        self.saved_count, self.chunks, self.saved_step = 0, [], None  # buffer rows in chunk files, the files
        self.facts = machine_facts()  # cpu, libraries, script_sha256
        self.machines = [dict(from_step=0) | self.facts]  # what ran each stretch of steps; a resume adds one
        self.elapsed_before, self._t0 = 0.0, time.perf_counter()
        self.log = self.lock = self.stop_signal = self.resumed = self.tensorboard = None
        self.checkpoint_due = False

    def elapsed(self) -> float:
        return self.elapsed_before + time.perf_counter() - self._t0

    def new_episode(self, rebuild_env: bool) -> None:
        """A reused pybullet env is not bit-identical to a fresh one after reset(seed): after a checkpoint
        the env is rebuilt, so a resumed run starts from exactly the same env state."""
        seed, self.episode_reward = int(self.rng.integers(2**31)), 0.0
        if rebuild_env and self.env is not None:
            self.env.close()
        if rebuild_env or self.env is None:
            self.env, self.obs = fresh_env(self.cfg.env, seed)
        else:
            self.obs, _ = self.env.reset(seed=seed)

    def next_episode(self) -> None:
        """At an episode end: the checkpoint an evaluation asked for, then a new episode (in a rebuilt env)."""
        saving = self.checkpoint_due and self.t < self.cfg.max_timesteps
        if saving:
            self.log_line(f"# checkpoint at step {self.t} saved in {save_checkpoint(self):.3f} s")
            self.checkpoint_due = False
        self.new_episode(rebuild_env=saving)

    def stop_if_asked(self) -> None:
        """A SIGINT or SIGTERM ends the run at the next step, in training or in an evaluation."""
        if self.stop_signal is not None:
            raise Stopped(self.stop_signal)

    def finite_action(self, action: np.ndarray) -> np.ndarray:
        if not np.isfinite(action).all():  # diverged weights: name the loss that went first
            self.stats.check(self.t)
            raise DivergedError(f"non-finite action at step {self.t + 1}{self.stats.kept_note}")
        return action

    def log_line(self, text: str) -> None:
        print(text, flush=True)
        try:
            self.log.write(text + "\n")
            self.log.flush()
        except OSError as e:  # a full disk: name the file
            raise OSError(e.errno, e.strerror, self.paths.log) from None

    def log_episode(self) -> None:
        self.log_line(
            f"Total Timesteps: {self.t} Episode Num: {self.episode_num} Reward: {self.episode_reward:.6f}"
        )
        self.scalars({"train/episode_return": self.episode_reward}, self.t)

    def evaluate(self) -> None:
        """The deterministic policy's mean return, here and now, beside the interval's training means."""
        cfg, step, wall = self.cfg, self.t, self.elapsed()
        means = self.stats.interval(step)  # and checks for divergence
        if cfg.save_model:
            os.makedirs(os.path.dirname(self.paths.model_prefix), exist_ok=True)
            save_models(self.agent, self.paths.model_prefix)
        actor, threads = self.agent.actor, torch.get_num_threads()
        torch.set_num_threads(1)  # an evaluation is one row at a time: the same for any --threads
        try:
            avg = evaluate(actor.flat.detach(), actor.shapes, cfg.env, cfg.seed, cfg.eval_episodes, cfg.precision,
                           stop=self.stop_if_asked)  # fmt: skip
        finally:
            torch.set_num_threads(threads)
        before = self.history[-1] if self.history else Evaluation(0, None, 0.0)
        rate = (
            (step - before.timesteps) / max(wall - before.wall_seconds, 1e-9)
            if step > before.timesteps
            else None
        )
        self.history.append(Evaluation(step, avg, wall))
        self.train_rows.append(TrainRow(step, *means, rate))
        self.write_results()
        progress = progress_line(step, cfg.max_timesteps, wall, rate, means)
        for text in ("-" * 39, f"Average Reward over the Evaluation Step: {avg:.6f}", "-" * 39, progress):
            self.log_line(text)
        self.scalars(dict(zip(TB_TAGS, (avg, *means, rate))), step)
        self.checkpoint_due = True

    def write_results(self) -> None:
        cell = lambda v: "" if v is None else repr(v)
        rows = "".join(f"{s},{r!r},{w:.3f}\n" for s, r, w in self.history)
        train = "".join(",".join(map(cell, row)) + "\n" for row in self.train_rows)
        header, train_header = ",".join(Evaluation._fields), ",".join(TrainRow._fields)
        atomic_write(self.paths.csv, lambda f: f.write(f"{header}\n{rows}".encode()))
        atomic_write(self.paths.train_csv, lambda f: f.write(f"{train_header}\n{train}".encode()))
        atomic_write(self.paths.npy, lambda f: np.save(f, np.array([r for _, r, _ in self.history])))

    def scalars(self, values: dict, step: int) -> None:  # to TensorBoard, where asked; None: no update
        for tag, value in ((k, v) for k, v in values.items() if self.tensorboard and v is not None):
            self.tensorboard.add_scalar(tag, value, step)


def run_training(run: Run) -> int:
    """Open the log, run `train`, finish with a checkpoint; a stop or a failure says so in the record."""
    cfg, resumed, run._t0 = run.cfg, run.resumed, time.perf_counter()
    os.makedirs(os.path.dirname(run.paths.log), exist_ok=True)
    run.log = open(run.paths.log, "r+" if resumed else "w")
    run.log.truncate(resumed["offset"] if resumed else 0)  # what the run logged after its checkpoint
    run.log.seek(0, os.SEEK_END)
    on_signal = lambda n, _: setattr(run, "stop_signal", n)  # the next step, or evaluation step, stops
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if cfg.tensorboard:
            from torch.utils.tensorboard import SummaryWriter  # imported only when asked: slow to import

            purge = (run.t + 1 if run.history else 0) if resumed else None  # what came after the checkpoint
            run.tensorboard = SummaryWriter(run.paths.tensorboard, purge_step=purge)
        if resumed:
            more = "" if resumed["steps"] == cfg.max_timesteps else f" (extended from {resumed['steps']})"
            if resumed["threads"] != cfg.threads:
                more += f"; saved with --threads {resumed['threads']}, so not bit-identical"
            if changed := [k for k, v in run.facts.items() if run.machines[-1].get(k) != v]:
                more += f"; its {', '.join(changed)} changed since the checkpoint, so not necessarily bit-identical"
                run.machines.append(dict(from_step=run.t) | run.facts)
            run.log_line(f"# resumed at step {run.t} from {run.paths.state}; to step {cfg.max_timesteps}{more}")  # fmt: skip
            run.write_results()  # as the checkpoint has them: evaluations after it are made again
            write_record(run, "running")
        else:
            for line in header_lines(run.facts, cfg):
                run.log_line(line)
            save_checkpoint(run)  # before anything else is written: from here on, a stop or kill resumes
        if not run.history:  # the untrained policy, as the reference does (again where a stop cut it)
            run.evaluate()
            run.checkpoint_due = False
        train(run)
        secs = save_checkpoint(run, "finished")
        run.log_line(f"# finished {run.t} steps in {hms(run.elapsed())}; checkpoint saved in {secs:.2f} s")
        return 0
    except Stopped as e:  # the run goes on from its last checkpoint, as after a kill
        name, kept = signal.Signals(e.args[0]).name, run.saved_step
        stopped = f"stopped by {name} at step {run.t}; --resume goes on from the checkpoint at step {kept}"
        record_failure(run, stopped, "stopped")
        with contextlib.suppress(OSError):
            run.log_line(f"# {stopped}. Continue with: {resume_command(cfg)}")
        return 128 + e.args[0]
    except Exception as e:  # diverged, the disk refused a write, or the unforeseen (its traceback kept)
        failure = e if not isinstance(e, OSError) else ExitError(write_failure(e, cfg))
        record_failure(run, str(failure) if isinstance(failure, ExitError) else error_line(e))
        if failure is e:
            raise
        raise failure from None
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for closing in (c for c in (run.env, run.tensorboard, run.log) if c is not None):
            with contextlib.suppress(OSError):  # a full disk was said already
                closing.close()


def write_failure(e: OSError, cfg: Config | None) -> str:
    """A refused write (a full disk) as one line. Writes are atomic: the last checkpoint is whole."""
    resume = cfg and os.path.exists(RunPaths(cfg).state) and resume_command(cfg)
    then = f"continue with: {resume}" if resume else "start the run again (it has no checkpoint yet)"
    free = "free space there, then " if e.errno == errno.ENOSPC else ""
    return f"cannot write {e.filename or 'a file'}: {(e.strerror or error_line(e)).lower()}; {free}{then}"


def record_failure(run: Run, reason: str, status: str = "failed") -> None:
    with contextlib.suppress(OSError):  # unless the disk refuses that too
        write_record(run, status, reason)


# ---------------------------------------------------------------------------- command line
def parse_number(text: str, whole: bool):
    """argparse's type for a finite number; a whole one for counts, in the paper's notation too (5e5, 100)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or (whole and value != int(value)):
        raise argparse.ArgumentTypeError(f"not a {'whole' if whole else 'finite'} number: {text!r}")
    return int(value) if whole else value


def config_parser(description: str, prog: str, only: dict | None = None) -> argparse.ArgumentParser:
    """A flag per field of Config (or per field named in `only`, with the help given there, None: its own):
    bools as --x/--no-x, tuples as that many whole numbers, numbers by `parse_number`. A flag not given is
    absent from the parsed namespace. Usage errors are one line on stderr, exit 2."""
    parser = argparse.ArgumentParser(description=description, allow_abbrev=False)
    parser.error = lambda message: (sys.stderr.write(f"{prog}: error: {message}\n"), sys.exit(2))
    whole, real = (lambda t: parse_number(t, True)), (lambda t: parse_number(t, False))
    for f in (f for f in dataclasses.fields(Config) if only is None or f.name in only):
        shown = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
        kw = {"help": (only or {}).get(f.name) or f.metadata["help"] + ("" if f.default is None else f" (default: {shown})")}  # fmt: skip
        if f.type == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif isinstance(f.default, tuple):
            kw.update(type=whole, nargs=len(f.default), metavar=f.metadata.get("metavar"))
        else:
            kw.update(type={"int": whole, "float": real}.get(f.type, str), choices=f.metadata.get("choices"))
        parser.add_argument(f"--{f.name}", default=argparse.SUPPRESS, **kw)
    return parser


RUN_NAME = ("policy", "env", "seed")  # with --out, they name the run (RunPaths)
RUNTIME = tuple(f.name for f in dataclasses.fields(Config) if f.metadata.get("runtime"))


def config_from_args(argv: list[str]) -> tuple[Config, dict]:
    """The config, and the options the user gave explicitly (name -> value). With --resume, the config
    names the run and holds the runtime options; the rest comes from the checkpoint (`config_for_resume`)."""
    parser = config_parser(__doc__.split("\n\n")[0], "td3_ant.py")
    parser.epilog = "python tools/verify.py DIR --until N: make a recorded run again here and compare"
    given = vars(parser.parse_args(argv))
    if "hidden" in given:
        given["hidden"] = tuple(given["hidden"])
    if given.get("resume"):
        return Config(**{k: v for k, v in given.items() if k in (*RUNTIME, *RUN_NAME)}), given
    return Config(**given), given


def config_for_resume(cfg: Config, given: dict, saved_state: dict) -> Config:
    """The checkpoint's config; given flags must agree, except runtime ones and a larger --max_timesteps."""
    try:
        saved = dict(saved_state["config"], hidden=tuple(saved_state["config"]["hidden"]))
        merged = Config(**(saved | {k: getattr(cfg, k) for k in RUNTIME if k != "load_model"}))
    except (KeyError, TypeError, ValueError) as e:  # a UsageError among them
        raise UsageError(f"--resume: the checkpoint's config is damaged ({error_line(e)})") from None
    for name, value in given.items():
        value = numerics_named(value) if name == "numerics" else value
        if name not in (*RUNTIME, "max_timesteps") and value != saved[name]:
            raise UsageError(f"--resume: --{name} is {value!r} but the run under --out has {saved[name]!r}")
    steps = given.get("max_timesteps", saved["max_timesteps"])
    if steps < saved["max_timesteps"]:
        raise UsageError(f"--resume: --max_timesteps {steps} is below the run's {saved['max_timesteps']}")
    return dataclasses.replace(merged, max_timesteps=steps)  # a UsageError where it no longer fits


CPUS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1  # usable
MACHINE_CHECKS = [  # (holds, message): what a valid Config needs of this machine and its files
    (lambda c: c.threads <= CPUS, f"--threads must be 1 to {CPUS} (the CPUs), got {{c.threads}}"),
    (lambda c: not os.path.isdir(c.load_model), "--load_model {c.load_model} is a folder, not a file prefix"),
    (lambda c: not os.path.exists(c.out) or os.path.isdir(c.out), "--out {c.out} is a file, not a folder"),
]  # fmt: skip


def restart_with_numerics(numerics: str, command_line: bool) -> None:
    """numpy and torch read the numerics' variables as they load: a command loaded with others starts again,
    once (TD3_ANT_RESTARTED)."""
    if (numerics := numerics_named(numerics)) == NUMERICS_LOADED:
        return
    if command_line and os.environ.get("TD3_ANT_RESTARTED") != numerics:
        sys.stdout.flush()
        os.execve(
            sys.executable,
            sys.orig_argv,
            numerics_env(numerics, os.environ) | {"TD3_ANT_RESTARTED": numerics},
        )
    if NUMERICS_LOADED != numerics:
        raise UsageError(f"--numerics {numerics}: numpy and torch were loaded with {NUMERICS_LOADED} here; run td3_ant.py as a command")  # fmt: skip


def configure_torch(threads: int) -> None:
    """Threads (a log repeats per count), and flush-to-zero: denormals slow the update, TD3 cannot notice them."""
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


def main(argv: list[str] | None = None) -> int:
    command_line, argv, cfg, run = argv is None, sys.argv[1:] if argv is None else argv, None, None
    try:
        cfg, given = config_from_args(argv)
        paths, saved = RunPaths(cfg), None
        if cfg.resume:
            if not os.path.isfile(paths.state):
                raise UsageError(f"--resume: no checkpoint at {paths.state} (see --out, --env, --seed)")
            cfg = config_for_resume(cfg, given, saved := read_checkpoint(paths.state))
        for message in (message for holds, message in MACHINE_CHECKS if not holds(cfg)):
            raise UsageError(message.format(c=cfg))
        restart_with_numerics(cfg.numerics, command_line)  # may start this process again
        configure_torch(cfg.threads)
        prepare(run := Run(cfg, torch.device("cpu")), saved)
        if saved is not None and run.t >= cfg.max_timesteps:
            print(f"td3_ant.py: the run under {cfg.out} already has {run.t} steps; give more --max_timesteps")
            return 0
        return run_training(run)
    except UsageError as e:  # bad input: nothing is written
        sys.stderr.write(f"td3_ant.py: error: {e}\n")
        return 2
    except ExitError as e:
        sys.stderr.write(f"td3_ant.py: {e.label}: {e}\n")
        return e.code
    except OSError as e:  # the disk refused a write: every write is atomic, so the last checkpoint is intact
        sys.stderr.write(f"td3_ant.py: error: {write_failure(e, cfg)}\n")
        return 1
    except KeyboardInterrupt:  # before the run's own handlers: nothing written yet
        return 130
    finally:
        _ = run is not None and run.lock is not None and os.close(run.lock)


def prepare(run: Run, saved: dict | None) -> None:
    """What can refuse the run comes before its first write: --load_model, --out, the lock, a run there."""
    cfg, paths = run.cfg, run.paths
    if cfg.tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise UsageError("--tensorboard needs the tensorboard package (pip install tensorboard)")
    if saved is None and cfg.load_model:
        prefix = cfg.load_model.removesuffix("_actor.pth")
        try:
            load_models(run.agent, paths.model_prefix if prefix == "default" else prefix)
        except ValueError as e:
            raise UsageError(f"--load_model: {e}") from None
    try:
        os.makedirs(cfg.out, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {cfg.out} cannot be created ({error_line(e)})") from None
    run.lock = take_lock(paths)
    if saved is None and (found := [p for p in (paths.state, paths.csv) if os.path.exists(p)]):
        raise UsageError(f"a run already exists ({found[0]}): --resume it, or choose another --out")
    if saved is not None:
        restore(run, read_checkpoint(paths.state))  # read again under the lock: the latest one


with c_output_silenced(2):  # registers AntBulletEnv-v0 and the other Bullet envs; silences pybullet's banner
    import pybullet  # noqa: F401
    import pybullet_envs_gymnasium  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
