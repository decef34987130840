#!/usr/bin/env python3
"""Twin-Delayed DDPG (TD3) on pybullet's AntBulletEnv-v0, in one file, with the paper's Table 1.

The paper: "Twin-Delayed DDPG: A Deep Reinforcement Learning Technique to Model a Continuous Movement of an
Intelligent Robot Agent"; TD3 itself: Fujimoto, van Hoof and Meger, "Addressing Function Approximation Error
in Actor-Critic Methods" (ICML 2018).

    python td3_ant.py --seed 0              # the paper's experiment: 5e5 steps on AntBulletEnv-v0
    python td3_ant.py --seed 0 --resume     # continue it after a stop or a kill, bit for bit
    python tools/verify.py results/runs/td3_seed0 --until 20000   # make a recorded run again and compare

Start reading at `Config`: the algorithm reads top to bottom down to `train`, Algorithm 1; below `# ===
machinery`, what stores, evaluates, logs and checkpoints a run. It runs copied alone (torch, numpy,
gymnasium, pybullet_envs_gymnasium; tensorboard for --tensorboard); it runs on the CPU."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import errno
import fcntl
import hashlib
import io
import json
import math
import os
import pathlib
import pickle
import platform
import re
import shlex
import signal
import sys
import time
import warnings
from collections import namedtuple

# ============================================================================ numerics
# MKL, torch, numpy, oneDNN and OpenBLAS pick their kernels by CPU as they load. The portable numerics hold
# each to one choice and `linear` pads the products that still differ: a run's log is the same on Intel and
# AMD x86-64 CPUs with AVX2 and FMA (docs/algorithm.md#reproducibility). Records name them portable-v2.
PORTABLE = {
    "MKL_CBWR": "AVX2,STRICT",  # MKL's strict AVX2 branch on Intel: AMD's bits for all but skinny products
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own kernels: sums and means, randn, tanh, Adam
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's AVX-512 loops (the envs' sin, cos)
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # oneDNN, behind some of torch's products
    "OPENBLAS_CORETYPE": "Haswell",  # numpy's OpenBLAS (np.linalg.norm in the envs' rewards)
}
# --numerics: the variables each sets; "portable" is the short name of portable-v2, the name runs record
NUMERICS = {"portable": PORTABLE, "portable-v2": PORTABLE, "native": {}}
# The other variables by which they choose kernels: a command clears these and PORTABLE's, then sets its own
CLEARED = ("MKL_ENABLE_INSTRUCTIONS", "DNNL_MAX_CPU_ISA", "NPY_ENABLE_CPU_FEATURES")


def numerics_asked(argv: list[str]) -> str:
    """The numerics a command line asks for, read before numpy and torch load: --numerics; without it, native
    for --precision bf16 and portable otherwise. An unknown name reads as the default (Config refuses it)."""
    asked = {}
    for arg, following in zip(argv, [*argv[1:], ""]):
        name, equals, value = arg.partition("=")
        if name in ("--numerics", "--precision"):
            asked[name] = value if equals else following
    if asked.get("--numerics") in NUMERICS:
        return asked["--numerics"]
    return "native" if asked.get("--precision") == "bf16" else "portable"  # as Config's default


# numpy and torch read these variables once, as they load, so a command sets what its flags ask for first.
# Only a --resume can learn later (from its checkpoint) that its run needs others: it starts again, once.
RESTARTED_WITH = os.environ.pop("TD3_ANT_NUMERICS", None)  # set by `restart_with_numerics`
if __name__ == "__main__":
    for name in (*PORTABLE, *CLEARED):
        os.environ.pop(name, None)
    os.environ.update(NUMERICS[RESTARTED_WITH or numerics_asked(sys.argv[1:])])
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


def option(default, doc: str, **kw):
    """A Config field and its command-line flag: `doc` is its --help, `kw` argparse's (`config_parser`)."""
    return dataclasses.field(default=default, metadata={"help": doc, **kw})


@dataclasses.dataclass
class Config:
    """Every knob of a run, valid as made: `Config()` is the paper's Table 1 TD3 (TD3's paper where Table 1
    is silent), `Config(policy="DDPG")` the DDPG-style preset; explicit values win over the preset."""

    env: str = option("AntBulletEnv-v0", "gymnasium id of the environment (flat Box spaces)")
    seed: int = option(0, "random seed of torch, numpy and the environments, 0 to 2**31 - 1")
    start_timesteps: int = option(10_000, "steps of uniform random actions before learning starts")
    eval_freq: int = option(5_000, "evaluate the deterministic policy every this many steps")
    max_timesteps: int = option(500_000, "total environment steps of the run")
    save_model: bool = option(True, "write the networks and optimizers under models/ at every evaluation")
    expl_noise: float = option(0.1, "std of the Gaussian exploration noise, times max_action")
    batch_size: int = option(100, "transitions per update")
    discount: float = option(0.99, "discount factor gamma")
    tau: float = option(0.005, "target network update rate (Polyak averaging)")
    policy_noise: float = option(None, "std of the target policy smoothing noise, times max_action")
    noise_clip: float = option(0.5, "clip of the target policy smoothing noise, times max_action")
    policy_freq: int = option(None, "actor and targets updated every this many critic updates (delayed)")
    twin: bool = option(None, "twin critics, the target takes their minimum (TD3: on; --no-twin: one critic)")
    buffer_size: int = option(1_000_000, "replay buffer capacity (the paper's STEP 1 says 20000, TD3 1e6)")
    lr: float = option(1e-3, "Adam learning rate of actor and critics")
    eval_episodes: int = option(10, "episodes per evaluation")
    policy: str = option("TD3", "TD3, or DDPG (one critic, policy_noise 0, policy_freq 1)", choices=PRESETS)
    hidden: tuple = option((400, 300), "hidden layer sizes of actor and critics", metavar=("H1", "H2"))
    precision: str = option("fp32", "fp32, or bf16 for the middle layers' products", choices=["fp32", "bf16"])
    numerics: str = option(None, "portable: one log on AVX2+FMA x86-64; native (bf16's)", choices=NUMERICS)
    # Runtime options say how this command runs, not what the run is: a resume takes them from its command
    # line (--load_model only starts a run); one with other --threads logs that it is no longer bit-identical.
    out: str = option(".", "folder of the run: results/, models/ and checkpoints/ go under it", runtime=True)
    resume: bool = option(False, "continue the run under --out from its latest checkpoint", runtime=True)
    threads: int = option(1, "torch CPU threads, 1 to the CPU count (a log repeats per count)", runtime=True)
    load_model: str = option("", "start from saved weights: a models/ prefix, or 'default'", runtime=True)
    tensorboard: bool = option(False, "also write TensorBoard events under <out>/tensorboard/", runtime=True)

    def __post_init__(self):
        if self.policy not in PRESETS:
            raise UsageError(f"--policy must be one of {', '.join(PRESETS)}, got {self.policy!r}")
        for name, value in PRESETS[self.policy].items():
            if getattr(self, name) is None:
                setattr(self, name, value)
        self.hidden = tuple(self.hidden)
        if self.numerics is None:  # bfloat16 products are each CPU's own: portable holds for fp32
            self.numerics = "native" if self.precision == "bf16" else "portable"
        if self.numerics == "portable":
            self.numerics = "portable-v2"  # as runs record it
        check_ranges(self)


# ============================================================================ replay buffer
Batch = namedtuple("Batch", "s a r not_done s2")  # transitions, in the order the buffer stores them


class ReplayBuffer:
    """A preallocated ring of transitions, one row per step laid out as [s | a | r | not_done | s'].
    Transition k (0-based, ever added) is row k % capacity."""

    # outside state_dict(): sizes, from env and config; the rows, which a checkpoint keeps in chunk files as
    # they are added (`save_buffer_rows`); `add`'s scratch row
    NOT_STATE = ("obs_dim", "act_dim", "capacity", "width", "rows", "staging")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int):
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.capacity = capacity
        self.width = row_width(obs_dim, act_dim)
        self.rows = torch.zeros((capacity, self.width), dtype=torch.float32)
        self.count = 0
        self.staging = np.empty(self.width, dtype=np.float32)

    @property
    def size(self) -> int:
        return min(self.count, self.capacity)

    def add(self, s, a, r: float, not_done: float, s2) -> None:
        o, n = self.obs_dim, self.act_dim
        row = self.staging
        row[:o] = s
        row[o : o + n] = a
        row[o + n] = r
        row[o + n + 1] = not_done
        row[o + n + 2 :] = s2
        self.rows[self.count % self.capacity].copy_(torch.from_numpy(row))
        self.count += 1

    def split(self, rows: torch.Tensor) -> Batch:
        """Column views of rows."""
        return Batch(*rows.split((self.obs_dim, self.act_dim, 1, 1, self.obs_dim), dim=1))

    def sample(self, batch_size: int) -> Batch:
        """Uniform with replacement over the filled rows."""
        idx = torch.randint(0, self.size, (batch_size,))
        return self.split(self.rows.index_select(0, idx))

    def state_dict(self) -> dict:
        return {"count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.count = state["count"]


# ============================================================================ networks
ACTOR = ("l1", "l2", "l3")  # the TD3 author's nn.Linear names: input, middle and output layer
CRITICS = (("l1", "l2", "l3"), ("l4", "l5", "l6"))  # Q1 and Q2, one network file as the TD3 author's Critic


def critic_count(cfg: Config) -> int:
    """Twin critics, or one (--no-twin)."""
    return 2 if cfg.twin else 1


class FlatParams:
    """A network's parameters as leaf views into one flat tensor, and their gradients into another: Adam
    steps a whole network in one fused kernel, and a Polyak average is one lerp_."""

    def __init__(self, tensors: dict[str, torch.Tensor], trainable: bool = True):
        self.shapes = {k: tuple(v.shape) for k, v in tensors.items()}
        self.flat = torch.cat([v.detach().reshape(-1) for v in tensors.values()])
        self.grad = torch.zeros_like(self.flat) if trainable else None
        self.flat.grad = self.grad
        self.params = views(self.flat, self.shapes)  # by nn.Linear name: "l1.weight", ...
        if trainable:
            grads = views(self.grad, self.shapes)
            for name, view in self.params.items():
                self.params[name] = torch.nn.Parameter(view)  # shares the flat storage
                self.params[name].grad = grads[name]

    def frozen_copy(self) -> FlatParams:
        return FlatParams(self.state_dict(), trainable=False)

    @torch.no_grad()
    def lerp_(self, source: FlatParams, weight: float) -> None:
        """self <- weight * source + (1 - weight) * self, every parameter at once."""
        self.flat.lerp_(source.flat, weight)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Copies of the parameters by nn.Linear name: the TD3 author's model-file layout."""
        return {name: view.detach().clone() for name, view in self.params.items()}

    @torch.no_grad()
    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.flat.copy_(torch.cat([state[name].reshape(-1) for name in self.shapes]))


def init_mlp(sizes: tuple, names: tuple) -> dict[str, torch.Tensor]:
    """Layers `names` of the given sizes, drawn as nn.Linear draws them."""
    out = {}
    for name, fan_in, fan_out in zip(names, sizes, sizes[1:]):
        layer = torch.nn.Linear(fan_in, fan_out)
        out[f"{name}.weight"] = layer.weight.detach()
        out[f"{name}.bias"] = layer.bias.detach()
    return out


def mlp(p: dict, x: torch.Tensor, names: tuple) -> torch.Tensor:
    """input -> ReLU -> middle -> ReLU -> output; the middle product in its weight's dtype (in_precision)."""
    first, middle, last = names
    h = F.relu(linear(p, first, x))
    h = F.relu(linear(p, middle, h.to(p[middle + ".weight"].dtype))).float()
    return linear(p, last, h)


def actor_forward(p: dict, s: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """state -> hidden -> ReLU -> hidden -> ReLU -> action_dim -> tanh, scaled to the action bounds."""
    return torch.addcmul(shift, torch.tanh(mlp(p, s, ACTOR)), scale)


def critic_forward(p: dict, sa: torch.Tensor, c: int = 0) -> torch.Tensor:
    """Critic c on (state, action) concatenated at the first layer: hidden -> ReLU -> hidden -> ReLU -> 1."""
    return mlp(p, sa, CRITICS[c])


# ============================================================================ TD3
class TD3:
    """Actor, twin critics, their targets and Adam optimizers; `update` is the paper's Algorithm 1."""

    NETWORKS = ("actor", "critic")  # each with <name>_target and <name>_optimizer
    # outside state_dict(): what the config and the env's action bounds make
    NOT_STATE = ("cfg", "dtype", "low", "high", "scale", "shift", "policy_noise", "noise_clip", "n_critics")

    def __init__(self, obs_dim: int, act_dim: int, low, high, cfg: Config):
        self.cfg = cfg
        self.dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[cfg.precision]  # of the products
        self.low = torch.as_tensor(low, dtype=torch.float32)
        self.high = torch.as_tensor(high, dtype=torch.float32)
        self.scale = (self.high - self.low) / 2
        self.shift = (self.high + self.low) / 2
        self.policy_noise = self.scale * cfg.policy_noise  # absolute, per action dimension
        self.noise_clip = self.scale * cfg.noise_clip
        self.n_critics = critic_count(cfg)
        self.actor = FlatParams(init_mlp((obs_dim, *cfg.hidden, act_dim), ACTOR))
        critics = [init_mlp((obs_dim + act_dim, *cfg.hidden, 1), q) for q in CRITICS[: self.n_critics]]
        self.critic = FlatParams({k: v for q in critics for k, v in q.items()})
        self.actor_target = self.actor.frozen_copy()
        self.critic_target = self.critic.frozen_copy()
        self.actor_optimizer = torch.optim.Adam([self.actor.flat], lr=cfg.lr, fused=True)  # one kernel each
        self.critic_optimizer = torch.optim.Adam([self.critic.flat], lr=cfg.lr, fused=True)
        self.updates = 0

    def product_params(self, net: FlatParams) -> dict:
        """A network's parameters in the precision of the products."""
        return in_precision(net.params, self.dtype)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        s = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
        return actor_forward(self.product_params(self.actor), s, self.scale, self.shift)[0].numpy()

    @torch.no_grad()
    def target_action(self, s2: torch.Tensor) -> torch.Tensor:
        """Target policy smoothing: a~ = actor_target(s') + clip(N(0, policy_noise), -c, c), within bounds."""
        noise = torch.randn_like(s2[:, : self.low.shape[0]]) * self.policy_noise
        noise = torch.max(torch.min(noise, self.noise_clip), -self.noise_clip)
        a2 = actor_forward(self.product_params(self.actor_target), s2, self.scale, self.shift) + noise
        return torch.max(torch.min(a2, self.high), self.low)

    @torch.no_grad()
    def td_target(self, r: torch.Tensor, not_done: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        """y = r + discount * not_done * min_i Q_i'(s', a~): clipped double Q-learning."""
        sa2 = torch.cat((s2, self.target_action(s2)), 1)
        critic_target = self.product_params(self.critic_target)
        q_next = critic_forward(critic_target, sa2, 0)
        for c in range(1, self.n_critics):
            q_next = torch.min(q_next, critic_forward(critic_target, sa2, c))
        return r + self.cfg.discount * not_done * q_next

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One critic step; every policy_freq-th call also one actor step and the Polyak averages. Returns
        statistics by name (STATISTICS) as 0-d tensors, not synced to the host; actor_loss only after an
        actor step."""
        # critics: minimise sum_i MSE(Q_i(s, a), y) against the one target y
        y = self.td_target(batch.r, batch.not_done, batch.s2)
        critic = self.product_params(self.critic)
        sa = torch.cat((batch.s, batch.a), 1)
        q = [critic_forward(critic, sa, c) for c in range(self.n_critics)]
        critic_loss = sum(F.mse_loss(q_c, y) for q_c in q)
        self.critic.grad.zero_()
        critic_loss.backward()
        self.critic_optimizer.step()
        self.updates += 1
        stats = {"critic_loss": critic_loss.detach(), "q_mean": q[0].detach().mean()}
        if self.updates % self.cfg.policy_freq == 0:
            # delayed policy update: the actor maximises Q1(s, actor(s))
            pi = actor_forward(self.product_params(self.actor), batch.s, self.scale, self.shift)
            sa_pi = torch.cat((batch.s, pi), 1)
            actor_loss = -critic_forward(self.product_params(self.critic), sa_pi, 0).mean()
            self.actor.grad.zero_()
            actor_loss.backward(inputs=list(self.actor.params.values()))  # no weight gradients in the critic
            self.actor_optimizer.step()
            # the targets follow slowly: theta' <- tau * theta + (1 - tau) * theta'
            self.critic_target.lerp_(self.critic, self.cfg.tau)
            self.actor_target.lerp_(self.actor, self.cfg.tau)
            stats["actor_loss"] = actor_loss.detach()
        return stats

    def state_dict(self) -> dict:
        state = {"updates": self.updates}
        for name in self.NETWORKS:
            for part in (name, name + "_target", name + "_optimizer"):
                state[part] = getattr(self, part).state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.updates = state["updates"]
        for name in self.NETWORKS:
            for part in (name, name + "_target", name + "_optimizer"):
                getattr(self, part).load_state_dict(state[part])


# ============================================================================ training loop
def train(run: Run) -> None:
    """Algorithm 1. `run` holds agent, buffer, env, counters and RNG; its methods log, evaluate, save."""
    cfg, agent, buffer, rng = run.cfg, run.agent, run.buffer, run.rng
    low, high = run.low, run.high
    run.new_episode(rebuild_env=True)  # a run, or a resume, starts at an episode's start in a fresh env
    while run.t < cfg.max_timesteps:
        run.stop_if_asked()  # a SIGINT or SIGTERM ends the run here; --resume goes on from its checkpoint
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
            run.stats.add(agent.update(buffer.sample(cfg.batch_size)))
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
# checkpoint (`Run.new_episode`), so that a resumed run goes on exactly as the uninterrupted one. Each part
# with state has state_dict() and load_state_dict(), as torch's modules and optimizers do; a checkpoint is
# those dicts by name (`checkpoint_parts`), and tests/test_state.py fails on an attribute that is in neither
# a part's state_dict() nor its NOT_STATE.


# ---------------------------------------------------------------------------- numerics, products
def numerics_of(environ) -> str:
    """The numerics numpy and torch load with under `environ`: portable-v2, native, or mixed."""
    chosen = [name for name in (*PORTABLE, *CLEARED) if name in environ]
    if not chosen:
        return "native"
    if chosen == list(PORTABLE) and all(environ[k] == v for k, v in PORTABLE.items()):
        return "portable-v2"
    return "mixed"


def numerics_env(numerics: str, environ) -> dict:
    """`environ` with the variables of `numerics`, and without the others."""
    others = {k: v for k, v in environ.items() if k not in PORTABLE and k not in CLEARED}
    return others | NUMERICS[numerics]


NUMERICS_LOADED = numerics_of(os.environ)  # what numpy and torch loaded with in this process


def restart_with_numerics(numerics: str, command_line: bool) -> None:
    """A command that loaded other numerics than `numerics` starts again with them, once; a caller that
    imported td3_ant (or a restart that did not take) is refused."""
    if numerics == NUMERICS_LOADED:
        return
    if not command_line or RESTARTED_WITH is not None:
        raise UsageError(
            f"--numerics {numerics}: numpy and torch were loaded with {NUMERICS_LOADED} here; "
            "run td3_ant.py as a command"
        )
    environ = numerics_env(numerics, os.environ)
    environ["TD3_ANT_NUMERICS"] = numerics
    sys.stdout.flush()
    os.execve(sys.executable, sys.orig_argv, environ)


# MKL computes skinny products (few rows, or few columns in a factor) with other kernels on AMD than on Intel
# CPUs. Under portable numerics a product with one row or one output is a broadcast multiply and a row sum,
# torch's own kernels; other products are padded with zeros to at least PAD rows, inputs and outputs (the
# backward pass's products have the inputs as columns), where MKL's kernels agree, and the padding is dropped
# (a zero changes no kept value). Every product of the networks goes through `linear`
# (tests/test_products.py fails on one that does not).
PORTABLE_LOADED = NUMERICS_LOADED == "portable-v2"
PAD = 16


def linear(params: dict, name: str, x: torch.Tensor) -> torch.Tensor:
    """The layer `name` of `params` (nn.Linear's weight and bias by name) on x."""
    w, b = params[name + ".weight"], params[name + ".bias"]
    rows, inputs, outputs = x.shape[0], w.shape[1], w.shape[0]
    if not PORTABLE_LOADED or x.dtype != torch.float32:  # bfloat16 products are native only
        return F.linear(x, w, b)
    if min(rows, inputs, outputs) >= PAD:
        return F.linear(x, w, b)
    if min(rows, outputs) == 1:
        return (x.unsqueeze(-2) * w).sum(-1) + b
    if inputs < PAD:
        x = F.pad(x, (0, PAD - inputs))
        w = F.pad(w, (0, PAD - inputs))
    if rows < PAD:
        x = F.pad(x, (0, 0, 0, PAD - rows))
    if outputs < PAD:
        w = F.pad(w, (0, 0, 0, PAD - outputs))
        b = F.pad(b, (0, PAD - outputs))
    return F.linear(x, w, b)[:rows, :outputs]


MIDDLE_LAYERS = {ACTOR[1], *(q[1] for q in CRITICS)}  # the hidden-by-hidden products, most of the work


def in_precision(params: dict, dtype: torch.dtype) -> dict:
    """The parameters as the products use them: for bf16, the middle layers cast per use (differentiably).
    The first layers stay fp32 (as wide as the observation, no faster in bfloat16), and so do the last: a Q
    value's bits beyond bfloat16's 8-bit mantissa matter for its loss."""
    if dtype == torch.float32:
        return params
    cast = {}
    for name, value in params.items():
        layer = name.split(".")[0]
        cast[name] = value.to(dtype) if layer in MIDDLE_LAYERS else value
    return cast


def views(flat: torch.Tensor, shapes: dict) -> dict[str, torch.Tensor]:
    """Views of consecutive stretches of `flat`, by name, in the given shapes."""
    stretches = flat.split([math.prod(shape) for shape in shapes.values()])
    return {name: part.view(shape) for (name, shape), part in zip(shapes.items(), stretches)}


def row_width(obs_dim: int, act_dim: int) -> int:
    """Floats per replay row: [s | a | r | not_done | s']."""
    return 2 * obs_dim + act_dim + 2


# ---------------------------------------------------------------------------- refusals
class UsageError(ValueError):
    """Bad input, refused before the run writes: one line on stderr, exit 2."""


class ExitError(Exception):
    """Ends the program: `td3_ant.py: <label>: <message>` on stderr, exit `code`."""

    code = 1
    label = "error"


class DivergedError(ExitError):
    """A loss or an action went non-finite: the last good checkpoint is kept."""

    code = 3
    label = "diverged"


class Stopped(BaseException):
    """SIGINT or SIGTERM (its number): exit 128 + it; a BaseException, which no `except Exception` takes."""


def error_line(e: BaseException) -> str:
    """An exception as one line: its type and the first line of its message."""
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:200]}" if text else type(e).__name__


POSITIVE = (
    "start_timesteps",
    "eval_freq",
    "max_timesteps",
    "batch_size",
    "buffer_size",
    "eval_episodes",
    "policy_freq",
    "lr",
    "threads",
)
NON_NEGATIVE = ("seed", "expl_noise", "policy_noise", "noise_clip")


def check_ranges(cfg: Config) -> None:
    """Config's own checks: the first value out of its range is a UsageError naming its flag."""
    for name in POSITIVE:
        value = getattr(cfg, name)
        if not value > 0:
            raise UsageError(f"--{name} must be positive, got {value}")
    for name in NON_NEGATIVE:
        value = getattr(cfg, name)
        if not value >= 0:
            raise UsageError(f"--{name} must be >= 0, got {value}")
    if cfg.start_timesteps > cfg.max_timesteps:
        raise UsageError(
            f"--start_timesteps ({cfg.start_timesteps}) exceeds --max_timesteps ({cfg.max_timesteps})"
        )
    if cfg.batch_size > cfg.buffer_size:
        raise UsageError(f"--batch_size ({cfg.batch_size}) exceeds --buffer_size ({cfg.buffer_size})")
    if not 0 < cfg.tau <= 1:
        raise UsageError(f"--tau must be in (0, 1], got {cfg.tau}")
    if not 0 <= cfg.discount <= 1:
        raise UsageError(f"--discount must be in [0, 1], got {cfg.discount}")
    if not 0 < min(cfg.hidden) <= max(cfg.hidden) <= 100_000:
        raise UsageError(f"--hidden must be 1..100000, got {cfg.hidden}")
    if cfg.seed >= 2**31:
        raise UsageError(f"--seed must be 0 to 2**31 - 1, got {cfg.seed}")
    if cfg.numerics not in NUMERICS:
        raise UsageError(f"--numerics must be portable, portable-v2 or native, got {cfg.numerics!r}")
    if cfg.numerics != "native" and cfg.precision != "fp32":
        raise UsageError(
            "--numerics portable is for fp32 (bfloat16 products run on each CPU's own kernels): "
            "use --numerics native"
        )


CPUS = len(os.sched_getaffinity(0))  # the CPUs this process may use (td3_ant.py runs on Linux)


def check_machine(cfg: Config) -> None:
    """What a valid Config needs of this machine and its files: a UsageError where it is not so."""
    if cfg.threads > CPUS:
        raise UsageError(f"--threads must be 1 to {CPUS} (the CPUs), got {cfg.threads}")
    if os.path.isdir(cfg.load_model):
        raise UsageError(f"--load_model {cfg.load_model} is a folder, not a file prefix")
    if os.path.exists(cfg.out) and not os.path.isdir(cfg.out):
        raise UsageError(f"--out {cfg.out} is a file, not a folder")


# ---------------------------------------------------------------------------- model files
def save_models(agent: TD3, prefix: str) -> None:
    """The TD3 author's layout, from the agent's parts: <prefix>_actor.pth and _critic.pth (parameters by
    nn.Linear name), _actor_optimizer.pth and _critic_optimizer.pth."""
    for name in TD3.NETWORKS:
        for part in (name, name + "_optimizer"):
            state = getattr(agent, part).state_dict()
            atomic_write(f"{prefix}_{part}.pth", torch_writer(state))


def load_models(agent: TD3, prefix: str) -> None:
    """save_models' files, of which only the actor's must be there (an actor alone starts the critics
    afresh); the targets copy the networks. The TD3 author's _actor.pth and _critic.pth load too; its
    optimizer files, Adam over each tensor, do not fit this one flat tensor's Adam and are refused.
    ValueError names a file that does not fit."""
    if not os.path.isfile(prefix + "_actor.pth"):
        raise ValueError(f"no actor file {prefix}_actor.pth")
    for name in TD3.NETWORKS:
        net = getattr(agent, name)
        path = f"{prefix}_{name}.pth"
        if os.path.isfile(path):
            net.load_state_dict(checked_parameters(load_file(path), net.shapes, path))
        path = f"{prefix}_{name}_optimizer.pth"
        if os.path.isfile(path):
            state = load_file(path)
            optimizer = getattr(agent, name + "_optimizer")
            try:
                check_adam_state(state, net)
                optimizer.load_state_dict(state)
            except (AttributeError, KeyError, RuntimeError, TypeError, ValueError) as e:
                raise ValueError(f"{path} does not fit ({error_line(e)})") from None
            for group in optimizer.param_groups:  # the file's moments, this run's --lr
                group["lr"] = agent.cfg.lr
        getattr(agent, name + "_target").load_state_dict(net.state_dict())


def checked_parameters(tensors, shapes: dict, path: str) -> dict:
    """`tensors` where they are a network's parameters of these shapes; else ValueError naming `path`."""
    if not isinstance(tensors, dict) or set(tensors) != set(shapes):
        raise ValueError(f"{path} does not hold this network's parameters")
    for name, shape in shapes.items():
        found = tuple(getattr(tensors[name], "shape", ()))
        if found != shape:
            raise ValueError(f"{path}: {name} has shape {found}, this env needs {shape}")
    return tensors


def check_adam_state(state: dict, net: FlatParams) -> None:
    """A ValueError where Adam's moments in `state` are not of `net`'s flat tensor's shape (Adam's own
    load_state_dict counts parameters, not their sizes)."""
    for moments in state["state"].values():
        for key in ("exp_avg", "exp_avg_sq"):
            found = tuple(moments[key].shape)
            needed = tuple(net.flat.shape)
            if found != needed:
                raise ValueError(f"its {key} has shape {found}, this network needs {needed}")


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
    sys.stdout.flush()
    sys.stderr.flush()
    original = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(original, fd)
        os.close(original)
        os.close(devnull)


def make_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    """A fresh environment. Unknown ids, and spaces other than flat Box observations and bounded flat Box
    actions, are usage errors."""
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UsageError(f"unknown --env {env_id!r}{hint}")
    kwargs = {"render_mode": render_mode} if render_mode else {}
    try:
        env = gym.make(env_id, **kwargs)
    except (gym.error.Error, ImportError) as e:  # registered, but its package is missing (MuJoCo's, Box2D's)
        raise UsageError(f"--env {env_id}: {error_line(e)}") from None
    refusal = space_refusal(env)
    if refusal:
        env.close()
        raise UsageError(f"--env {env_id}: {refusal}")
    return env


def space_refusal(env: gym.Env) -> str:
    """Why TD3 cannot run on the env's spaces ("" where it can): it needs flat Box spaces, bounded actions."""
    actions, observations = env.action_space, env.observation_space
    if not isinstance(actions, gym.spaces.Box):
        kind = type(actions).__name__
        return f"needs a continuous (Box) action space, not {kind}"
    if not (np.isfinite(actions.low).all() and np.isfinite(actions.high).all()):
        return "needs finite action bounds (uniform random actions and the tanh scale are drawn in them)"
    if not isinstance(observations, gym.spaces.Box):
        return f"needs a Box observation space, not {type(observations).__name__}"
    if len(observations.shape) != 1 or len(actions.shape) != 1:
        return f"needs flat observations and actions, not of shapes {observations.shape} and {actions.shape}"
    return ""


def env_dims(env_id: str) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(observation size, action size, action low, action high) of an env, made once to look."""
    probe = make_env(env_id)
    probe.close()
    obs_dim = probe.observation_space.shape[0]
    actions = probe.action_space
    return obs_dim, actions.shape[0], actions.low.astype(np.float32), actions.high.astype(np.float32)


def fresh_env(env_id: str, seed: int, render_mode: str | None = None) -> tuple[gym.Env, np.ndarray]:
    """A new env and its first observation after reset(seed): identical in any process."""
    env = make_env(env_id, render_mode)
    with c_output_silenced(1):
        obs, _ = env.reset(seed=seed)
    return env, obs


def evaluate_policy(actor: dict, env_id, seed, episodes, precision="fp32", on_step=None, stop=None) -> float:
    """Mean return of the deterministic actor (its parameters by name) over `episodes` episodes of a fresh
    env seeded seed + 100. `on_step(env, steps)` (tools/watch.py's video) runs before each step, True ends
    the episode; `stop()` may raise to end it all. One thread: an evaluation is one row at a time, and its
    numbers are the same for any --threads."""
    actor = in_precision(actor, torch.bfloat16 if precision == "bf16" else torch.float32)
    env, obs = fresh_env(env_id, seed + 100, render_mode="rgb_array" if on_step else None)
    low = torch.as_tensor(env.action_space.low, dtype=torch.float32)
    high = torch.as_tensor(env.action_space.high, dtype=torch.float32)
    scale = (high - low) / 2
    shift = (high + low) / 2
    total = 0.0
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            for episode in range(episodes):
                if episode > 0:
                    obs, _ = env.reset()
                done = False
                steps = 0
                while not done:
                    if on_step is not None and on_step(env, steps):
                        break
                    if stop is not None:
                        stop()
                    s = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
                    action = actor_forward(actor, s, scale, shift)[0].numpy()
                    obs, reward, terminated, truncated, _ = env.step(action)
                    total += float(reward)
                    done = terminated or truncated
                    steps += 1
    finally:  # a stop inside it ends it: its env goes too
        env.close()
        torch.set_num_threads(threads)
    return total / episodes


# ---------------------------------------------------------------------------- what a run reports
# The statistics `update` returns, by name. Each is averaged over the updates of an evaluation interval that
# returned it, and goes under its name to the train CSV, under its tag to TensorBoard and with its label to
# the progress line: a new statistic is one entry here and one in `update`'s return.
Statistic = namedtuple("Statistic", "tag label")
STATISTICS = {
    "critic_loss": Statistic("losses/critic", "critic loss"),
    "actor_loss": Statistic("losses/actor", "actor loss"),
    "q_mean": Statistic("q/mean", "Q"),
}
TRAIN_COLUMNS = ("timesteps", *STATISTICS, "steps_per_s")  # of the train CSV; a row is a dict of them
Evaluation = namedtuple("Evaluation", "timesteps avg_reward wall_seconds")  # a row of the CSV


class TrainStats:
    """Per evaluation interval, the sum and the count of each statistic in one tensor: added per update
    without waiting for the values, read and checked once per evaluation (a divergence named by its steps)."""

    NOT_STATE = ("divergence_note", "zero", "one")  # outside state_dict(): a message's end, constants

    def __init__(self, divergence_note: str):
        self.sums = torch.zeros(2 * len(STATISTICS))  # the sums in STATISTICS' order, then the counts
        self.finite_through = 0  # the last step whose sums were found finite
        self.divergence_note = divergence_note
        self.zero = torch.zeros(())
        self.one = torch.ones(())

    def add(self, stats: dict[str, torch.Tensor]) -> None:
        values = [stats.get(name, self.zero) for name in STATISTICS]
        counts = [self.one if name in stats else self.zero for name in STATISTICS]
        self.sums.add_(torch.stack(values + counts))

    def check(self, t: int) -> None:
        finite = torch.isfinite(self.sums).tolist()
        for name, is_finite in zip(STATISTICS, finite):
            if not is_finite:
                steps = f"{self.finite_through + 1}-{t}"
                raise DivergedError(
                    f"non-finite {STATISTICS[name].label} in steps {steps}{self.divergence_note}"
                )
        self.finite_through = t

    def interval(self, t: int) -> dict[str, float | None]:
        """The means over the updates since the last call, by name; None where no update gave it."""
        self.check(t)
        values = self.sums.tolist()
        self.sums.zero_()
        sums, counts = values[: len(STATISTICS)], values[len(STATISTICS) :]
        return {name: s / n if n else None for name, s, n in zip(STATISTICS, sums, counts)}

    def state_dict(self) -> dict:
        return {"sums": self.sums.clone(), "finite_through": self.finite_through}

    def load_state_dict(self, state: dict) -> None:
        self.sums.copy_(state["sums"])
        self.finite_through = state["finite_through"]


def hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def progress_line(step: int, total: int, wall: float, rate: float | None, means: dict) -> str:
    """The log's line after each evaluation: steps, wall time, speed, ETA and the interval's means."""
    eta = f"ETA {hms((total - step) / rate)}" if rate else "ETA ?"
    line = f"Progress: {step}/{total} steps ({100 * step / total:.1f}%) | elapsed {hms(wall)}"
    line += f" | {rate or 0:.0f} steps/s | {eta}"
    for name, value in means.items():
        if value is not None:
            line += f" | {STATISTICS[name].label} {value:.2f}"
    return line


def write_results(run: Run) -> None:
    """The CSV (a row per evaluation), the train CSV (the interval's statistics) and the rewards as .npy."""
    csv_lines = [",".join(Evaluation._fields)]
    for step, reward, wall in run.history:
        csv_lines.append(f"{step},{reward!r},{wall:.3f}")
    train_lines = [",".join(TRAIN_COLUMNS)]
    for row in run.train_rows:
        train_lines.append(",".join(csv_cell(row[column]) for column in TRAIN_COLUMNS))
    csv_text = "\n".join(csv_lines) + "\n"
    train_text = "\n".join(train_lines) + "\n"
    rewards = np.array([e.avg_reward for e in run.history])
    atomic_write(run.paths.csv, lambda f: f.write(csv_text.encode()))
    atomic_write(run.paths.train_csv, lambda f: f.write(train_text.encode()))
    atomic_write(run.paths.npy, lambda f: np.save(f, rewards))


def csv_cell(value) -> str:
    return "" if value is None else repr(value)


# ---------------------------------------------------------------------------- the machine a run is on
NUMBER_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16")  # the CPU flags that change numbers


def machine_facts(cpuinfo: str = "/proc/cpuinfo") -> dict:
    """What a run's numbers depend on besides config and threads, as the record's fields: the CPU (its ids
    None where a virtual machine hides them), the libraries, the script."""
    info = {}
    with contextlib.suppress(OSError):
        first_processor = pathlib.Path(cpuinfo).read_text().split("\n\n")[0]
        for line in first_processor.splitlines():
            key, _, value = line.partition(":")
            info[key.strip()] = value.strip()
    mkl = re.search(r"Math Kernel Library Version ([\d.]+)", torch.__config__.show())
    with open(__file__, "rb") as f:
        script = hashlib.sha256(f.read()).hexdigest()[:12]
    cpu = {
        "vendor": info.get("vendor_id", "unknown"),
        "model_name": info.get("model name", "unknown"),
        "family": cpu_number(info, "cpu family"),
        "model": cpu_number(info, "model"),
        "stepping": cpu_number(info, "stepping"),
        "flags": [f for f in NUMBER_FLAGS if f in info.get("flags", "").split()],
        "machine": platform.machine() or "unknown",
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
    }
    libraries = {
        "torch": str(torch.__version__),
        "mkl": mkl[1] if mkl else "none",
        "numpy": np.__version__,
        "libc": " ".join(platform.libc_ver()).strip() or "unknown libc",
    }
    return {"cpu": cpu, "libraries": libraries, "script_sha256": script}


def cpu_number(info: dict, key: str) -> int | None:
    value = info.get(key, "")
    return int(value) if value.isdigit() else None


def header_lines(facts: dict, name: str, cfg: Config) -> list[str]:
    """The log's first lines, from the record's fields: script and run, CPU, numerics, config."""
    cpu, libs = facts["cpu"], facts["libraries"]
    ids = [f"{key} {cpu[key]}" for key in ("family", "model", "stepping") if cpu[key] is not None]
    cpu_ids = " ".join(ids) or "model unknown"
    numerics = NUMERICS_LOADED
    held = [f"{key}={value.replace(' ', ',')}" for key, value in NUMERICS.get(NUMERICS_LOADED, {}).items()]
    if held:
        numerics += f" ({' '.join(held)})"
    settings = " ".join(f"{key}={value}" for key, value in run_settings(cfg).items())
    return [
        f"# td3_ant.py sha256:{facts['script_sha256']} {name}: torch {libs['torch']}",
        f"# cpu: {cpu['model_name']} ({cpu['vendor']} {cpu_ids}, {' '.join(cpu['flags'])}); "
        f"torch CPU capability {cpu['torch_capability']}",
        f"# numerics: {numerics}; torch {libs['torch']}, MKL {libs['mkl']}, numpy {libs['numpy']}, "
        f"{libs['libc']}",
        f"# {settings}",
    ]


def run_settings(cfg: Config) -> dict:
    """The config as the log's header and the record give it: without --resume, which says only how it ran."""
    settings = dataclasses.asdict(cfg)
    del settings["resume"]
    return settings


def memory_free(proc: str = "/proc", cgroups: str = "/sys/fs/cgroup") -> int | None:
    """Bytes this process can have: the least of MemAvailable and each cgroup v2 memory.max up from this
    process's cgroup (a container's, a cluster job's); None where neither is known."""
    free = []
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in pathlib.Path(proc, "meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                free.append(int(line.split()[1]) * 1024)
        membership = pathlib.Path(proc, "self", "cgroup").read_text()  # cgroup v2: "0::/path/of/it"
        cgroup = membership.split("0::", 1)[1].split()[0]
        parts = [part for part in cgroup.split("/") if part]
        for depth in range(len(parts), -1, -1):  # this cgroup and each above it
            limit = pathlib.Path(cgroups, *parts[:depth], "memory.max")
            with contextlib.suppress(OSError, ValueError):  # "max" (no limit), or no such file
                free.append(int(limit.read_text()))
    return min(free, default=None)


FLOAT_BYTES = 4
NETWORK_COPIES = 5  # each parameter's value, gradient, Adam's two moments, target


def memory_refusal(cfg: Config, obs_dim: int, act_dim: int) -> str:
    """Why the replay buffer and the networks of `cfg` do not fit in this run's memory ("" if they do)."""
    free = memory_free()
    if free is None:
        return ""
    parameters = mlp_size(cfg, obs_dim, act_dim) + critic_count(cfg) * mlp_size(cfg, obs_dim + act_dim, 1)
    networks = FLOAT_BYTES * NETWORK_COPIES * parameters
    replay = FLOAT_BYTES * cfg.buffer_size * row_width(obs_dim, act_dim)
    can_have = f"this run can have {gigabytes(free)}"
    if replay > free:
        return f"--buffer_size {cfg.buffer_size} needs {gigabytes(replay)} of replay memory; {can_have}"
    hidden = " ".join(map(str, cfg.hidden))
    if networks > free:
        return f"--hidden {hidden} needs {gigabytes(networks)} for the networks; {can_have}"
    if replay + networks > free:
        return f"the replay buffer and the networks need {gigabytes(replay + networks)} together; {can_have}"
    return ""


def mlp_size(cfg: Config, n_in: int, n_out: int) -> int:
    """Parameters of a network with cfg's hidden layers."""
    sizes = (n_in, *cfg.hidden, n_out)
    return sum((a + 1) * b for a, b in zip(sizes, sizes[1:]))


def gigabytes(n: int) -> str:
    return f"{n / 1e9:.3g} GB"


# ---------------------------------------------------------------------------- files: atomic, locked
def atomic_write(path: str, write) -> None:
    """`write(file)` into a temp file beside `path`, fsync, rename: a kill leaves the old file or the new,
    never half. A refused write (a full disk) is an OSError naming `path`."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fd = os.open(folder, os.O_RDONLY)  # the rename itself reaches the disk
        os.fsync(fd)
        os.close(fd)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror or str(e), path) from None
        raise


def torch_writer(obj):
    """atomic_write's writer of torch.save(obj), made in memory first: a full disk is a plain OSError."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return lambda f: f.write(buffer.getvalue())


class RunPaths:
    """The files of one run (`cfg`'s policy, env, seed) under --out, in the TD3 author's layout."""

    def __init__(self, cfg):
        self.name = f"{cfg.policy}_{cfg.env}_{cfg.seed}"
        self.model_prefix = os.path.join(cfg.out, "models", self.name)
        self.tensorboard = os.path.join(cfg.out, "tensorboard", self.name)
        results = os.path.join(cfg.out, "results", self.name)
        self.csv = results + ".csv"
        self.train_csv = results + "_train.csv"
        self.npy = results + ".npy"
        self.log = results + ".log"
        self.record = results + ".json"
        self.ckpt_dir = os.path.join(cfg.out, "checkpoints", self.name)
        self.checkpoint = os.path.join(self.ckpt_dir, "state.pt")
        self.buffer_dir = os.path.join(self.ckpt_dir, "buffer")
        self.lock = os.path.join(cfg.out, f".td3_ant-{self.name}.lock")

    def chunk(self, start: int, stop: int) -> str:
        return os.path.join(self.buffer_dir, f"{start:012d}-{stop:012d}.npy")


def take_lock(paths: RunPaths) -> int:
    """One writer per run: an exclusive flock on the returned descriptor, held until main closes it or the
    process ends (a SIGKILL releases it too)."""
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
CHECKPOINT_FORMAT = "td3_ant-checkpoint-v5"
RECORD_FORMAT = "td3_ant-run-v2"


def checkpoint_parts(run: Run) -> dict:
    """The parts a checkpoint holds by name, besides its format and config: each one's state_dict()."""
    return {
        "agent": run.agent,
        "buffer": run.buffer,
        "buffer_files": run.buffer_files,
        "stats": run.stats,
        "run": run,
    }


def save_checkpoint(run: Run, status: str = "running") -> float:
    """The buffer rows added since the last checkpoint to a new chunk file (a checkpoint costs what was
    added), then the state file renamed into place, then the chunk files the ring has overwritten go; then
    the run record says `status`. Returns its seconds."""
    t0 = time.perf_counter()
    run.stats.check(run.t)  # never save diverged weights
    run.log.flush_tensorboard()  # what a resume keeps: it purges the steps after this
    run.buffer_files.save_new_rows()
    state = {"format": CHECKPOINT_FORMAT, "config": dataclasses.asdict(run.cfg)}
    for name, part in checkpoint_parts(run).items():
        state[name] = part.state_dict()
    atomic_write(run.paths.checkpoint, torch_writer(state))
    run.checkpoint_step = run.t
    run.buffer_files.remove_unlisted()
    write_record(run, status)
    return time.perf_counter() - t0


def restore(run: Run, checkpoint: dict) -> None:
    """save_checkpoint's mirror: each part's load_state_dict(), then the buffer's rows from their chunk
    files; `run.resumed_from` says what the checkpoint's run was: its config, and what of this machine
    differs from the last one that ran it. Damaged or incomplete: a UsageError."""
    try:
        for name, part in checkpoint_parts(run).items():
            part.load_state_dict(checkpoint[name])
        run.buffer_files.load_rows()
        saved_config = Config(**checkpoint["config"])
        last_machine = run.machines[-1]
        changed = [key for key, value in run.this_machine.items() if last_machine.get(key) != value]
    except Exception as e:
        message = f"--resume: {run.paths.checkpoint} is damaged or incomplete ({error_line(e)})"
        raise UsageError(message) from None
    run.checkpoint_step = run.t
    run.resumed_from = {"config": saved_config, "machine_changed": changed}


class BufferFiles:
    """The replay buffer's rows in a checkpoint, as chunk files of the rows added between two checkpoints:
    a checkpoint costs what was added. Its state is the list of chunks the checkpoint needs."""

    NOT_STATE = ("buffer", "paths")  # the run's buffer and files

    def __init__(self, buffer: ReplayBuffer, paths: RunPaths):
        self.buffer = buffer
        self.paths = paths
        self.chunks: list[tuple[int, int]] = []  # (start, stop) of the transitions in each file

    def save_new_rows(self) -> None:
        """The rows added since the last chunk file, to a new one; chunks the ring has overwritten leave the
        list (their files go once the checkpoint that no longer lists them is in place)."""
        buffer = self.buffer
        os.makedirs(self.paths.buffer_dir, exist_ok=True)
        saved_through = self.chunks[-1][1] if self.chunks else 0
        if buffer.count > saved_through:
            start = max(saved_through, buffer.count - buffer.capacity)
            rows = buffer.rows[torch.arange(start, buffer.count) % buffer.capacity].numpy()
            atomic_write(self.paths.chunk(start, buffer.count), lambda f: np.save(f, rows))
            self.chunks.append((start, buffer.count))
        oldest_kept = buffer.count - buffer.capacity
        self.chunks = [chunk for chunk in self.chunks if chunk[1] > oldest_kept]

    def remove_unlisted(self) -> None:
        listed = {os.path.basename(self.paths.chunk(*chunk)) for chunk in self.chunks}
        for name in set(os.listdir(self.paths.buffer_dir)) - listed:
            os.unlink(os.path.join(self.paths.buffer_dir, name))

    def load_rows(self) -> None:
        """The rows the ring holds, from the listed chunk files: a ValueError where they do not cover them."""
        buffer = self.buffer
        needed_from = max(0, buffer.count - buffer.capacity)
        reached = self.chunks[0][0] if self.chunks else needed_from
        if reached > needed_from:
            raise ValueError(
                f"the chunk files start at transition {reached}, the ring holds {needed_from} on"
            )
        for start, stop in self.chunks:
            if start != reached:
                raise ValueError(f"no chunk file holds transitions {reached} to {start}")
            reached = stop
        if reached != buffer.count:
            raise ValueError(f"the chunk files end at transition {reached}, the buffer has {buffer.count}")
        for start, stop in self.chunks:
            path = self.paths.chunk(start, stop)
            rows = np.load(path)
            if rows.shape != (stop - start, buffer.width):
                raise ValueError(f"{path} holds {rows.shape} rows")
            buffer.rows[torch.arange(start, stop) % buffer.capacity] = torch.from_numpy(rows)

    def state_dict(self) -> dict:
        return {"chunks": self.chunks}

    def load_state_dict(self, state: dict) -> None:
        self.chunks = list(state["chunks"])


def read_checkpoint(path: str) -> dict:
    try:
        checkpoint = load_file(path)
    except ValueError as e:
        raise UsageError(f"--resume: {e}") from None
    found = checkpoint.get("format") if isinstance(checkpoint, dict) else None
    if found != CHECKPOINT_FORMAT:
        raise UsageError(
            f"--resume: {path} is not a {CHECKPOINT_FORMAT} checkpoint (format: {found}); the td3_ant.py "
            "that wrote it resumes it"
        )
    return checkpoint


def write_record(run: Run, status: str, reason: str = "") -> None:
    """results/<run>.json, what tools read (the log is for people). status: running, finished, stopped or
    failed, `reason` saying why for the last two; `checkpoint`: the step --resume continues from."""
    last = None
    if run.history:
        last = run.history[-1]._asdict()
        last["wall_seconds"] = round(last["wall_seconds"], 3)
    record = {
        "format": RECORD_FORMAT,
        "name": run.paths.name,
        "status": status,
        "reason": reason,
        "steps": run.t,
        "max_timesteps": run.cfg.max_timesteps,
        "evaluations": len(run.history),
        "last_evaluation": last,
        "checkpoint": run.checkpoint_step,
        "steps_per_s": run.train_rows[-1]["steps_per_s"] if run.train_rows else None,
        "elapsed": round(run.elapsed(), 3),
        "pid": os.getpid(),
        "resume_command": resume_command(run.cfg),
        "config": run_settings(run.cfg),
    }
    record |= run.this_machine  # cpu, libraries, script_sha256
    record["machines"] = run.machines
    text = json.dumps(record, indent=1) + "\n"
    atomic_write(run.paths.record, lambda f: f.write(text.encode()))


def resume_command(cfg: Config) -> str:
    """The command that continues the run: its folder and its name (--policy only where not TD3)."""
    flags = f"--out {shlex.quote(cfg.out)} --env {cfg.env} --seed {cfg.seed}"
    if cfg.policy != "TD3":
        flags += f" --policy {cfg.policy}"
    return f"python td3_ant.py {flags} --resume"


# ---------------------------------------------------------------------------- the run
class RunLog:
    """What a run says as it goes: lines for people on stdout and in <run>.log, and with --tensorboard its
    numbers as TensorBoard events."""

    def __init__(self, path: str):
        self.path = path
        self.file = None
        self.tensorboard = None

    def open(self, cut_at: int | None) -> None:
        """A new log, or (`cut_at`, a resume's) the run's log without what it said after its checkpoint."""
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        if cut_at is None:
            self.file = open(self.path, "w")
        else:
            self.file = open(self.path, "r+")
            self.file.truncate(cut_at)
            self.file.seek(0, os.SEEK_END)

    def open_tensorboard(self, folder: str, purge_step: int | None) -> None:
        """Events under `folder`; a resume's `purge_step` drops those the run wrote after its checkpoint."""
        from torch.utils.tensorboard import SummaryWriter  # imported only when asked: slow to import

        self.tensorboard = SummaryWriter(folder, purge_step=purge_step)

    def line(self, text: str) -> None:
        print(text, flush=True)
        try:
            self.file.write(text + "\n")
            self.file.flush()
        except OSError as e:  # a full disk: name the file
            raise OSError(e.errno, e.strerror, self.path) from None

    def scalars(self, values: dict, step: int) -> None:
        """To TensorBoard, where asked; None (no update gave it) is left out."""
        if self.tensorboard is None:
            return
        for tag, value in values.items():
            if value is not None:
                self.tensorboard.add_scalar(tag, value, step)

    def flush_tensorboard(self) -> None:
        if self.tensorboard is not None:
            self.tensorboard.flush()

    def offset(self) -> int:
        return self.file.tell()

    def close(self) -> None:
        for opened in (self.tensorboard, self.file):
            if opened is not None:
                with contextlib.suppress(OSError):  # a full disk was said already
                    opened.close()


class Run:
    """Everything a run is: a checkpoint captures it, a resume continues it exactly. `train` drives it."""

    NOT_STATE = (  # outside state_dict():
        "cfg",  # the config, and what it makes:
        "paths",
        "low",
        "high",
        "agent",  # the parts a checkpoint saves on their own (`checkpoint_parts`)
        "buffer",
        "buffer_files",
        "stats",
        "env",  # a checkpoint is at an episode's end, and a new env follows it
        "obs",
        "episode_reward",
        "this_machine",  # of this process
        "started",
        "log",
        "lock_fd",
        "stop_signal",
        "resumed_from",  # what the checkpoint this process resumed from said of its run: restore sets it
        "checkpoint_step",  # the step of the latest checkpoint, saved or restored
        "checkpoint_due",  # set by an evaluation, cleared by the checkpoint that follows it
    )

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.paths = RunPaths(cfg)
        obs_dim, act_dim, self.low, self.high = env_dims(cfg.env)
        refusal = memory_refusal(cfg, obs_dim, act_dim)
        if refusal:  # before allocating
            raise UsageError(refusal)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)  # exploration noise, random actions, episode seeds
        self.agent = TD3(obs_dim, act_dim, self.low, self.high, cfg)
        self.buffer = ReplayBuffer(obs_dim, act_dim, cfg.buffer_size)
        self.buffer_files = BufferFiles(self.buffer, self.paths)
        self.stats = TrainStats(f"; the last good checkpoint is kept in {self.paths.ckpt_dir}")
        self.t = 0  # environment steps done
        self.episode_num = 0  # episodes finished
        self.env = None
        self.obs = None
        self.episode_reward = 0.0
        self.history: list[Evaluation] = []  # one per evaluation, as the CSV has them
        self.train_rows: list[dict] = []  # one per evaluation, as the train CSV has them (TRAIN_COLUMNS)
        self.this_machine = machine_facts()  # cpu, libraries, script_sha256
        self.machines = [dict(from_step=0) | self.this_machine]  # what ran each stretch; a resume may add one
        self.elapsed_before = 0.0  # seconds the run took before this process
        self.log_offset = 0  # the log's length at the checkpoint a resume goes on from
        self.started = time.perf_counter()  # this process's start
        self.log = RunLog(self.paths.log)
        self.lock_fd = None
        self.stop_signal = None
        self.resumed_from = None
        self.checkpoint_step = None
        self.checkpoint_due = False

    def state_dict(self) -> dict:
        """Counters, RNGs, history and machines of the run, plain types (a weights-only load refuses classes);
        the seconds and the log's length so far, which the resumed process goes on from."""
        return {
            "t": self.t,
            "episode_num": self.episode_num,
            "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state()},
            "history": [tuple(e) for e in self.history],
            "train_rows": self.train_rows,
            "machines": self.machines,
            "elapsed_before": self.elapsed(),
            "log_offset": self.log.offset(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.t = state["t"]
        self.episode_num = state["episode_num"]
        self.rng.bit_generator.state = state["rng"]["numpy"]
        torch.set_rng_state(state["rng"]["torch"])
        self.history = [Evaluation(*e) for e in state["history"]]
        self.train_rows = list(state["train_rows"])
        self.machines = list(state["machines"])
        self.elapsed_before = state["elapsed_before"]
        self.log_offset = state["log_offset"]

    def elapsed(self) -> float:
        return self.elapsed_before + time.perf_counter() - self.started

    def new_episode(self, rebuild_env: bool) -> None:
        """A reused pybullet env is not bit-identical to a fresh one after reset(seed): after a checkpoint
        the env is rebuilt, so a resumed run starts from exactly the same env state."""
        seed = int(self.rng.integers(2**31))
        self.episode_reward = 0.0
        if rebuild_env and self.env is not None:
            self.env.close()
        if rebuild_env or self.env is None:
            self.env, self.obs = fresh_env(self.cfg.env, seed)
        else:
            self.obs, _ = self.env.reset(seed=seed)

    def next_episode(self) -> None:
        """At an episode end: the checkpoint an evaluation asked for, then a new episode (in a new env)."""
        saving = self.checkpoint_due and self.t < self.cfg.max_timesteps
        if saving:
            seconds = save_checkpoint(self)
            self.log.line(f"# checkpoint at step {self.t} saved in {seconds:.3f} s")
            self.checkpoint_due = False
        self.new_episode(rebuild_env=saving)

    def stop_if_asked(self) -> None:
        """A SIGINT or SIGTERM ends the run at the next step, in training or in an evaluation."""
        if self.stop_signal is not None:
            raise Stopped(self.stop_signal)

    def finite_action(self, action: np.ndarray) -> np.ndarray:
        if not np.isfinite(action).all():  # diverged weights: name the loss that went first
            self.stats.check(self.t)
            raise DivergedError(f"non-finite action at step {self.t + 1}{self.stats.divergence_note}")
        return action

    def log_episode(self) -> None:
        self.log.line(
            f"Total Timesteps: {self.t} Episode Num: {self.episode_num} Reward: {self.episode_reward:.6f}"
        )
        self.log.scalars({"train/episode_return": self.episode_reward}, self.t)

    def evaluate(self) -> None:
        """The deterministic policy's mean return, here and now, beside the interval's training means; a
        checkpoint follows at the episode's end."""
        cfg = self.cfg
        step = self.t
        wall = self.elapsed()
        means = self.stats.interval(step)  # and checks for divergence
        if cfg.save_model:
            os.makedirs(os.path.dirname(self.paths.model_prefix), exist_ok=True)
            save_models(self.agent, self.paths.model_prefix)
        actor = self.agent.actor.params
        avg_reward = evaluate_policy(
            actor, cfg.env, cfg.seed, cfg.eval_episodes, cfg.precision, stop=self.stop_if_asked
        )
        before = self.history[-1] if self.history else Evaluation(0, None, 0.0)
        rate = None  # steps per second since the last evaluation
        if step > before.timesteps:
            rate = (step - before.timesteps) / max(wall - before.wall_seconds, 1e-9)
        self.history.append(Evaluation(step, avg_reward, wall))
        self.train_rows.append({"timesteps": step, **means, "steps_per_s": rate})
        report_evaluation(self, means, rate)
        self.checkpoint_due = True


def report_evaluation(run: Run, means: dict, rate: float | None) -> None:
    """The latest evaluation to the CSVs, the log (the TD3 author's lines, then the progress line) and
    TensorBoard."""
    latest = run.history[-1]
    write_results(run)
    run.log.line("-" * 39)
    run.log.line(f"Average Reward over the Evaluation Step: {latest.avg_reward:.6f}")
    run.log.line("-" * 39)
    run.log.line(progress_line(latest.timesteps, run.cfg.max_timesteps, latest.wall_seconds, rate, means))
    scalars = {"eval/avg_reward": latest.avg_reward}
    for name, value in means.items():
        scalars[STATISTICS[name].tag] = value
    scalars["perf/steps_per_s"] = rate
    run.log.scalars(scalars, latest.timesteps)


def run_training(run: Run) -> int:
    """Open the log, run `train`, finish with a checkpoint; a stop or a failure says so in the record."""
    cfg = run.cfg
    resuming = run.resumed_from is not None
    run.started = time.perf_counter()
    run.log.open(cut_at=run.log_offset if resuming else None)

    def on_signal(number, frame):  # the next step, or evaluation step, stops
        run.stop_signal = number

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    try:
        if cfg.tensorboard:
            purge_step = None
            if resuming:  # what came after the checkpoint
                purge_step = run.t + 1 if run.history else 0
            run.log.open_tensorboard(run.paths.tensorboard, purge_step)
        if resuming:
            log_resume(run)
            write_results(run)  # as the checkpoint has them: evaluations after it are made again
            write_record(run, "running")
        else:
            for line in header_lines(run.this_machine, run.paths.name, cfg):
                run.log.line(line)
            save_checkpoint(run)  # before training: from here on, a stop or kill resumes
        # the untrained policy, as the TD3 author's main.py does (again where a stop cut it)
        if not run.history:
            run.evaluate()
            run.checkpoint_due = False
        train(run)
        seconds = save_checkpoint(run, "finished")
        run.log.line(f"# finished {run.t} steps in {hms(run.elapsed())}; checkpoint saved in {seconds:.2f} s")
        return 0
    except Stopped as e:  # the run goes on from its last checkpoint, as after a kill
        name = signal.Signals(e.args[0]).name
        kept = run.checkpoint_step
        stopped = f"stopped by {name} at step {run.t}; --resume goes on from the checkpoint at step {kept}"
        record_end(run, stopped, "stopped")
        with contextlib.suppress(OSError):
            run.log.line(f"# {stopped}. Continue with: {resume_command(cfg)}")
        return 128 + e.args[0]
    except OSError as e:  # the disk refused a write: every write is atomic, so the last checkpoint is whole
        record_end(run, disk_error_line(e, cfg))
        raise
    except Exception as e:  # diverged, or the unforeseen (its traceback kept)
        record_end(run, str(e) if isinstance(e, ExitError) else error_line(e))
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if run.env is not None:
            run.env.close()
        run.log.close()


def log_resume(run: Run) -> None:
    """The log's line where a resume goes on: from which checkpoint, to which step, and what changed."""
    saved_config = run.resumed_from["config"]
    changed = run.resumed_from["machine_changed"]
    cfg = run.cfg
    more = ""
    if saved_config.max_timesteps != cfg.max_timesteps:
        more += f" (extended from {saved_config.max_timesteps})"
    if saved_config.threads != cfg.threads:
        more += f"; saved with --threads {saved_config.threads}, so not bit-identical"
    if changed:
        more += f"; its {', '.join(changed)} changed since the checkpoint, so not necessarily bit-identical"
    run.log.line(f"# resumed at step {run.t} from {run.paths.checkpoint}; to step {cfg.max_timesteps}{more}")


def disk_error_line(e: OSError, cfg: Config | None) -> str:
    """A refused write (a full disk) as one line. Writes are atomic: the last checkpoint is whole."""
    if cfg is not None and os.path.exists(RunPaths(cfg).checkpoint):
        then = f"continue with: {resume_command(cfg)}"
    else:
        then = "start the run again (it has no checkpoint yet)"
    free = "free space there, then " if e.errno == errno.ENOSPC else ""
    why = (e.strerror or error_line(e)).lower()
    return f"cannot write {e.filename or 'a file'}: {why}; {free}{then}"


def record_end(run: Run, reason: str, status: str = "failed") -> None:
    """The record says how the run ended; a record that cannot be written (a full disk) leaves the error
    that ended the run to be said."""
    with contextlib.suppress(Exception):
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


def parse_whole(text: str) -> int:
    return parse_number(text, whole=True)


def parse_real(text: str) -> float:
    return parse_number(text, whole=False)


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line on stderr, exit 2."""

    def error(self, message: str):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


NUMBER_TYPES = {"int": parse_whole, "float": parse_real}  # argparse's type of each Config field's type


def config_parser(description: str, prog: str, helps: dict | None = None) -> argparse.ArgumentParser:
    """A flag per field of Config, or per field named in `helps` with the help given there (None: its own):
    bools as --x/--no-x, tuples as that many whole numbers, numbers by `parse_number`. A flag not given is
    absent from the parsed namespace."""
    parser = OneLineParser(prog=prog, description=description, allow_abbrev=False)
    for f in dataclasses.fields(Config):
        if helps is not None and f.name not in helps:
            continue
        doc = f.metadata["help"]
        if f.default is not None:
            shown = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
            doc += f" (default: {shown})"
        if helps is not None and helps[f.name] is not None:
            doc = helps[f.name]
        kw = {"help": doc}
        if f.type == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif isinstance(f.default, tuple):
            kw.update(type=parse_whole, nargs=len(f.default), metavar=f.metadata.get("metavar"))
        else:
            kw.update(type=NUMBER_TYPES.get(f.type, str), choices=f.metadata.get("choices"))
        parser.add_argument(f"--{f.name}", default=argparse.SUPPRESS, **kw)
    return parser


RUN_NAME = ("policy", "env", "seed")  # with --out, they name the run (RunPaths)
RUNTIME = tuple(f.name for f in dataclasses.fields(Config) if f.metadata.get("runtime"))
RESUME_FLAGS = (*RUNTIME, *RUN_NAME)  # what a --resume's own config holds: the rest is the checkpoint's


def config_from_args(argv: list[str]) -> tuple[Config, dict]:
    """The config, and the options the user gave explicitly (name -> value). With --resume, the config
    names the run and holds the runtime options; the rest comes from the checkpoint (`config_for_resume`)."""
    parser = config_parser(__doc__.split("\n\n")[0], "td3_ant.py")
    parser.epilog = "python tools/verify.py DIR --until N: make a recorded run again here and compare"
    given = vars(parser.parse_args(argv))
    if "hidden" in given:
        given["hidden"] = tuple(given["hidden"])
    if given.get("resume") and given.get("load_model"):
        raise UsageError("--resume goes on from the run's checkpoint: --load_model is for a new run")
    if given.get("resume"):
        named = {name: value for name, value in given.items() if name in RESUME_FLAGS}
        return Config(**named), given
    return Config(**given), given


def config_for_resume(cfg: Config, given: dict, checkpoint: dict) -> Config:
    """The checkpoint's config, with this command's runtime options and --max_timesteps at least the run's;
    any other flag given must be what the checkpoint's config says."""
    runtime = {name: getattr(cfg, name) for name in RUNTIME if name != "load_model"}
    try:
        run_cfg = Config(**(checkpoint["config"] | runtime))
    except (KeyError, TypeError, ValueError) as e:  # a UsageError among them
        raise UsageError(f"--resume: the checkpoint's config is damaged ({error_line(e)})") from None
    for name, value in given.items():
        if name in RUNTIME or name == "max_timesteps":
            continue
        if not agrees(run_cfg, name, value):
            has = getattr(run_cfg, name)
            raise UsageError(f"--resume: --{name} is {value!r} but the run under --out has {has!r}")
    steps = given.get("max_timesteps", run_cfg.max_timesteps)
    if steps < run_cfg.max_timesteps:
        raise UsageError(f"--resume: --max_timesteps {steps} is below the run's {run_cfg.max_timesteps}")
    return dataclasses.replace(run_cfg, max_timesteps=steps)


def agrees(cfg: Config, name: str, value) -> bool:
    """Whether the flag `name` given as `value` says what `cfg` has, as Config reads it (--numerics portable
    is the run's portable-v2)."""
    try:
        with_value = dataclasses.replace(cfg, **{name: value})
    except UsageError:
        return False
    return getattr(with_value, name) == getattr(cfg, name)


def configure_torch(threads: int) -> None:
    """Threads (a log repeats per count); flush-to-zero: denormals slow the update, TD3 cannot notice them."""
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


def main(argv: list[str] | None = None) -> int:
    command_line = argv is None
    argv = sys.argv[1:] if command_line else argv
    cfg = None
    run = None
    try:
        cfg, given = config_from_args(argv)
        if cfg.resume:
            path = RunPaths(cfg).checkpoint
            if not os.path.isfile(path):
                raise UsageError(f"--resume: no checkpoint at {path} (see --out, --env, --seed)")
            cfg = config_for_resume(cfg, given, read_checkpoint(path))
        check_machine(cfg)
        restart_with_numerics(cfg.numerics, command_line)  # where this process loaded others
        configure_torch(cfg.threads)
        run = Run(cfg)
        open_run(run)
        if cfg.resume and run.t >= cfg.max_timesteps:
            print(f"td3_ant.py: the run under {cfg.out} already has {run.t} steps; give more --max_timesteps")
            return 0
        return run_training(run)
    except UsageError as e:  # bad input: the run's files are as they were
        sys.stderr.write(f"td3_ant.py: error: {e}\n")
        return 2
    except ExitError as e:
        sys.stderr.write(f"td3_ant.py: {e.label}: {e}\n")
        return e.code
    except OSError as e:  # the disk refused a write: every write is atomic, so the last checkpoint is whole
        sys.stderr.write(f"td3_ant.py: error: {disk_error_line(e, cfg)}\n")
        return 1
    except KeyboardInterrupt:  # before the run's own handlers, which stop at the next step
        return 130
    finally:
        if run is not None and run.lock_fd is not None:
            os.close(run.lock_fd)


def open_run(run: Run) -> None:
    """What can refuse the run comes before its first write: --tensorboard's package, --load_model, --out,
    the lock, a run already there. A resume then restores the checkpoint, read again under the lock."""
    cfg, paths = run.cfg, run.paths
    if cfg.tensorboard:
        try:  # imported only when asked: it is slow to import
            from torch.utils.tensorboard import SummaryWriter  # noqa: F401
        except ImportError as e:
            raise UsageError(f"--tensorboard needs the tensorboard package ({error_line(e)})") from None
    if cfg.load_model and not cfg.resume:
        prefix = cfg.load_model.removesuffix("_actor.pth")
        if prefix == "default":
            prefix = paths.model_prefix
        try:
            load_models(run.agent, prefix)
        except ValueError as e:
            raise UsageError(f"--load_model: {e}") from None
    try:
        os.makedirs(cfg.out, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out {cfg.out} cannot be created ({error_line(e)})") from None
    try:
        run.lock_fd = take_lock(paths)
        for folder in run_folders(run):
            os.makedirs(folder, exist_ok=True)
    except OSError as e:  # a folder this user cannot write, or a file where the run's folder goes
        raise UsageError(f"--out {cfg.out} cannot be written ({error_line(e)})") from None
    if cfg.resume:
        resume_from(run, read_checkpoint(paths.checkpoint))  # the latest one
        return
    found = [path for path in (paths.checkpoint, paths.csv) if os.path.exists(path)]
    if found:
        raise UsageError(f"a run already exists ({found[0]}): --resume it, or choose another --out")


def run_folders(run: Run) -> list[str]:
    """The folders a run writes into under --out."""
    folders = [os.path.dirname(run.paths.log), run.paths.buffer_dir]
    if run.cfg.save_model:
        folders.append(os.path.dirname(run.paths.model_prefix))
    if run.cfg.tensorboard:
        folders.append(run.paths.tensorboard)
    return folders


def resume_from(run: Run, checkpoint: dict) -> None:
    """The run as its checkpoint left it, its log there to go on, and a new stretch in its machines where
    this one differs from the one that saved it."""
    restore(run, checkpoint)
    log = run.paths.log
    if not os.path.isfile(log):
        raise UsageError(f"--resume: the run's log {log} is missing")
    if os.path.getsize(log) < run.log_offset:
        raise UsageError(f"--resume: the run's log {log} is shorter than at its checkpoint")
    if run.resumed_from["machine_changed"]:
        run.machines.append(dict(from_step=run.t) | run.this_machine)


with c_output_silenced(2):  # registers AntBulletEnv-v0 and the other Bullet envs; silences pybullet's banner
    import pybullet  # noqa: F401
    import pybullet_envs_gymnasium  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
