#!/usr/bin/env python3
"""Twin-Delayed DDPG (TD3) on pybullet's AntBulletEnv-v0, in one file.

Reproduces "Twin-Delayed DDPG: A Deep Reinforcement Learning Technique to Model a Continuous Movement
of an Intelligent Robot Agent" (TD3 of Fujimoto et al., 2018, with the paper's Table 1):

    python td3_ant.py --seed 0              # the paper's experiment: 5e5 steps on AntBulletEnv-v0
    python td3_ant.py --seed 0 --resume     # continue it after a kill, exactly where it was

The file reads in the order data flows: config -> replay buffer -> networks -> TD3 update ->
evaluation -> checkpoint -> training loop -> CLI.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import hashlib
import math
import multiprocessing as mp
import os
import queue
import signal
import sys
import time
import traceback
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

warnings.filterwarnings("ignore", module="gymnasium")  # its env checker's noise drowns the log
import gymnasium as gym  # noqa: E402


@contextlib.contextmanager
def _c_output_silenced(fd: int):
    """pybullet's C code prints to the process's fd 1 and 2 ('argv[0]=' on every connect, its build time
    on import); keep that out of the log and out of the one-line error messages."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved, devnull = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    try:
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


try:  # registers AntBulletEnv-v0 and the other Bullet envs in gymnasium
    with _c_output_silenced(2):
        import pybullet  # noqa: F401, E402  (imported here, where its build-time banner is silenced)
        import pybullet_envs_gymnasium  # noqa: F401, E402
except ImportError:  # pragma: no cover - the other gymnasium envs still work
    pybullet_envs_gymnasium = None

CHECKPOINT_FORMAT = "td3_ant-checkpoint-v1"


# ============================================================================ config
def _hp(default, doc, **kw):
    return field(default=default, metadata={"help": doc, **kw})


@dataclass
class Config:
    """Every knob of a run. The defaults are the paper's Table 1 (and TD3's paper where Table 1 is silent)."""
    env: str = _hp("AntBulletEnv-v0", "gymnasium id of the environment (any Box action space)")
    seed: int = _hp(0, "random seed of torch, numpy and the environments")
    start_timesteps: int = _hp(10_000, "steps of uniform random actions before learning starts")
    eval_freq: int = _hp(5_000, "evaluate the deterministic policy every this many steps")
    max_timesteps: int = _hp(500_000, "total environment steps of the run")
    save_model: bool = _hp(True, "write the actor/critic weights under models/ at every evaluation")
    expl_noise: float = _hp(0.1, "std of the Gaussian exploration noise, times max_action")
    batch_size: int = _hp(100, "transitions per update")
    discount: float = _hp(0.99, "discount factor gamma")
    tau: float = _hp(0.005, "target network update rate (Polyak averaging)")
    policy_noise: float = _hp(None, "std of the target policy smoothing noise, times max_action (TD3: 0.2)",
                              preset=True)
    noise_clip: float = _hp(0.5, "clip of the target policy smoothing noise, times max_action")
    policy_freq: int = _hp(None, "delayed policy updates: actor and targets every this many critic updates"
                                 " (TD3: 2)", preset=True)
    twin: bool = _hp(None, "twin critics, the target takes their minimum (TD3: on; --no-twin: one critic)",
                     preset=True)
    buffer_size: int = _hp(1_000_000, "replay buffer capacity (the paper's STEP 1 says 20000, its TD3 1e6)")
    lr: float = _hp(1e-3, "Adam learning rate of actor and critics")
    eval_episodes: int = _hp(10, "episodes per evaluation")
    policy: str = _hp("TD3", "TD3, or DDPG (presets: one critic, policy_noise 0, policy_freq 1)",
                      choices=("TD3", "DDPG"))
    hidden: tuple = _hp((400, 300), "hidden layer sizes of actor and critics", nargs=2)
    # runtime options: they change where and how fast a run goes, never what it computes
    out: str = _hp(".", "folder of the run: results/, models/ and checkpoints/ go under it", runtime=True)
    resume: bool = _hp(False, "continue the run found under --out from its latest checkpoint", runtime=True)
    device: str = _hp("auto", "auto, cpu or cuda", choices=("auto", "cpu", "cuda"), runtime=True)
    threads: int = _hp(1, "torch CPU threads of the training process (the log is reproducible per count)",
                       runtime=True)
    async_eval: bool = _hp(True, "evaluate in a worker process while training goes on", runtime=True)
    load_model: str = _hp("", "start from saved weights: a models/ file prefix, or 'default' for this run's",
                          runtime=True)
    eval_only: bool = _hp(False, "evaluate --load_model's actor and exit, no training", runtime=True)
    video: str = _hp("", "with --eval_only: render one episode to this .gif", runtime=True)
    video_steps: int = _hp(1000, "with --video: steps of the episode to render", runtime=True)


PRESETS = {"TD3": dict(twin=True, policy_noise=0.2, policy_freq=2),
           "DDPG": dict(twin=False, policy_noise=0.0, policy_freq=1)}
COUNTS = ("start_timesteps", "eval_freq", "max_timesteps", "batch_size", "buffer_size", "eval_episodes",
          "policy_freq", "video_steps")


class UsageError(Exception):
    """Bad input: reported as one line on stderr with exit code 2; nothing is written."""


class DivergedError(Exception):
    """A loss went non-finite: the run stops with exit code 3, its last good checkpoint kept."""


class EvalError(Exception):
    """An evaluation failed or its worker process died: the run stops with exit code 1, its last
    checkpoint kept (a resume runs the evaluation again)."""


def validate(cfg: Config) -> None:
    for name in COUNTS:
        if getattr(cfg, name) <= 0:
            raise UsageError(f"--{name} must be positive, got {getattr(cfg, name)}")
    if cfg.start_timesteps > cfg.max_timesteps and not cfg.eval_only:
        raise UsageError(f"--start_timesteps ({cfg.start_timesteps}) exceeds --max_timesteps ({cfg.max_timesteps})")
    if cfg.batch_size > cfg.buffer_size:
        raise UsageError(f"--batch_size ({cfg.batch_size}) exceeds --buffer_size ({cfg.buffer_size})")
    for name in ("expl_noise", "policy_noise", "noise_clip"):
        if getattr(cfg, name) < 0:
            raise UsageError(f"--{name} must be >= 0, got {getattr(cfg, name)}")
    if not 0 < cfg.tau <= 1:
        raise UsageError(f"--tau must be in (0, 1], got {cfg.tau}")
    if not 0 <= cfg.discount <= 1:
        raise UsageError(f"--discount must be in [0, 1], got {cfg.discount}")
    if not cfg.lr > 0:
        raise UsageError(f"--lr must be positive, got {cfg.lr}")
    if min(cfg.hidden) <= 0:
        raise UsageError(f"--hidden sizes must be positive, got {cfg.hidden}")
    if cfg.threads <= 0:
        raise UsageError(f"--threads must be positive, got {cfg.threads}")
    if cfg.video and not cfg.eval_only:
        raise UsageError("--video needs --eval_only")
    if cfg.video and not cfg.video.endswith(".gif"):
        raise UsageError(f"--video must name a .gif file, got {cfg.video!r}")
    if cfg.eval_only and not cfg.load_model:
        raise UsageError("--eval_only needs --load_model PATH|default")
    if cfg.eval_only and cfg.resume:
        raise UsageError("--eval_only and --resume exclude each other")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda: no CUDA device here (use --device cpu)")


def run_name(cfg: Config) -> str:
    return f"{cfg.policy}_{cfg.env}_{cfg.seed}"


def make_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    """A fresh environment. Unknown ids and non-Box action spaces are usage errors."""
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise UsageError(f"unknown --env {env_id!r}{hint}")
    env = gym.make(env_id, **({"render_mode": render_mode} if render_mode else {}))
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise UsageError(f"--env {env_id}: TD3 needs a continuous (Box) action space, "
                         f"this one is {type(env.action_space).__name__}")
    return env


def fresh_env(env_id: str, seed: int, render_mode: str | None = None) -> tuple[gym.Env, np.ndarray]:
    """A new env and its first observation after reset(seed): identical in any process."""
    env = make_env(env_id, render_mode)
    with _c_output_silenced(1):
        obs, _ = env.reset(seed=seed)
    return env, obs


# ============================================================================ replay buffer
class ReplayBuffer:
    """A preallocated ring of transitions, one row per step laid out as [s | a | r | not_done | s'].

    (s, a) sit side by side so a sampled batch feeds the critic without a concat; a whole batch is one
    randint and one gather. Transition k (0-based, ever added) lives in row k % capacity.
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device: torch.device):
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.width = 2 * obs_dim + act_dim + 2
        self.rows = torch.zeros((capacity, self.width), dtype=torch.float32, device=device)
        self.count = 0
        self._staging = np.empty(self.width, dtype=np.float32)

    @property
    def size(self) -> int:
        return min(self.count, self.capacity)

    def add(self, s, a, r: float, not_done: float, s2) -> None:
        o, n = self.obs_dim, self.act_dim
        row = self._staging
        row[:o], row[o:o + n], row[o + n], row[o + n + 1], row[o + n + 2:] = s, a, r, not_done, s2
        self.rows[self.count % self.capacity].copy_(torch.from_numpy(row))
        self.count += 1

    def split(self, batch: torch.Tensor):
        """Column views of a batch of rows: (sa, s, a, r, not_done, s2)."""
        o, n = self.obs_dim, self.act_dim
        return (batch[:, :o + n], batch[:, :o], batch[:, o:o + n], batch[:, o + n:o + n + 1],
                batch[:, o + n + 1:o + n + 2], batch[:, o + n + 2:])

    def sample(self, batch_size: int):
        """Uniform with replacement over the filled rows."""
        idx = torch.randint(0, self.size, (batch_size,), device=self.rows.device)
        return self.split(self.rows.index_select(0, idx))

    def rows_of(self, start: int, stop: int) -> np.ndarray:
        """The stored rows of transitions [start, stop); only the last `capacity` of them still exist."""
        start = max(start, stop - self.capacity, 0)
        idx = torch.arange(start, stop, device=self.rows.device) % self.capacity
        return self.rows.index_select(0, idx).cpu().numpy()

    def put_rows(self, start: int, rows: np.ndarray) -> None:
        idx = torch.arange(start, start + len(rows), device=self.rows.device) % self.capacity
        self.rows[idx] = torch.from_numpy(rows).to(self.rows.device)


# ============================================================================ networks
class FlatParams:
    """A network's parameters as views into one contiguous tensor, and their gradients into another.

    Adam then updates the whole network in one fused kernel, and a Polyak average is one lerp_.
    The views are ordinary leaf Parameters, so autograd accumulates straight into the flat gradient.
    """

    def __init__(self, tensors: dict[str, torch.Tensor], trainable: bool = True):
        self.shapes = {k: tuple(v.shape) for k, v in tensors.items()}
        device = next(iter(tensors.values())).device
        self.flat = torch.cat([v.detach().reshape(-1) for v in tensors.values()]).to(device)
        self.grad = torch.zeros_like(self.flat) if trainable else None
        self.flat.grad = self.grad
        self.p: dict[str, torch.Tensor] = {}
        offset = 0
        for name, shape in self.shapes.items():
            k = math.prod(shape)
            view = self.flat[offset:offset + k].view(shape)
            if trainable:
                view = torch.nn.Parameter(view)  # shares the flat storage
                view.grad = self.grad[offset:offset + k].view(shape)
            self.p[name] = view
            offset += k

    def leaves(self) -> list[torch.Tensor]:
        return list(self.p.values())

    def frozen_copy(self) -> "FlatParams":
        return FlatParams({k: v.detach().clone() for k, v in self.p.items()}, trainable=False)


def linear_init(fan_in: int, fan_out: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights (out, in) and bias drawn exactly as torch.nn.Linear draws them."""
    layer = torch.nn.Linear(fan_in, fan_out, device=device)
    return layer.weight.detach(), layer.bias.detach()


def init_actor(obs_dim: int, act_dim: int, hidden: tuple, device) -> dict[str, torch.Tensor]:
    sizes = (obs_dim, *hidden, act_dim)
    out = {}
    for i in range(3):
        out[f"l{i + 1}.weight"], out[f"l{i + 1}.bias"] = linear_init(sizes[i], sizes[i + 1], device)
    return out


def init_critics(obs_dim: int, act_dim: int, hidden: tuple, n: int, device) -> dict[str, torch.Tensor]:
    """n independent Q networks in the TD3 author's layout: Q1 is l1-l3, Q2 is l4-l6."""
    sizes = (obs_dim + act_dim, *hidden, 1)
    out = {}
    for c in range(n):
        for i in range(3):
            out[f"l{3 * c + i + 1}.weight"], out[f"l{3 * c + i + 1}.bias"] = linear_init(sizes[i], sizes[i + 1], device)
    return out


def actor_forward(p: dict, s: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """state -> 400 -> ReLU -> 300 -> ReLU -> action_dim -> tanh, scaled to the action bounds."""
    h = F.relu(F.linear(s, p["l1.weight"], p["l1.bias"]))
    h = F.relu(F.linear(h, p["l2.weight"], p["l2.bias"]))
    return torch.addcmul(shift, torch.tanh(F.linear(h, p["l3.weight"], p["l3.bias"])), scale)


def critic_forward(p: dict, sa: torch.Tensor, c: int = 0) -> torch.Tensor:
    """Critic c on (state, action) concatenated at the first layer: 400 -> ReLU -> 300 -> ReLU -> 1."""
    w = lambda i: (p[f"l{3 * c + i}.weight"], p[f"l{3 * c + i}.bias"])  # noqa: E731
    h = F.relu(F.linear(sa, *w(1)))
    h = F.relu(F.linear(h, *w(2)))
    return F.linear(h, *w(3))


# ============================================================================ TD3 update
class TD3:
    """Actor, twin critics, their targets and Adam optimizers; `update` is the paper's Algorithm 1."""

    def __init__(self, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray, cfg: Config,
                 device: torch.device):
        self.cfg, self.device = cfg, device
        t = lambda x: torch.as_tensor(x, dtype=torch.float32, device=device)  # noqa: E731
        self.low, self.high = t(low), t(high)
        self.scale, self.shift = (self.high - self.low) / 2, (self.high + self.low) / 2
        self.policy_noise = self.scale * cfg.policy_noise   # absolute, per action dimension
        self.noise_clip = self.scale * cfg.noise_clip
        self.actor = FlatParams(init_actor(obs_dim, act_dim, cfg.hidden, device))
        self.n_critics = 2 if cfg.twin else 1
        self.critic = FlatParams(init_critics(obs_dim, act_dim, cfg.hidden, self.n_critics, device))
        self.actor_target, self.critic_target = self.actor.frozen_copy(), self.critic.frozen_copy()
        fused = device.type in ("cpu", "cuda")
        self.actor_opt = torch.optim.Adam([self.actor.flat], lr=cfg.lr, fused=fused)
        self.critic_opt = torch.optim.Adam([self.critic.flat], lr=cfg.lr, fused=fused)
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        s = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        return actor_forward(self.actor.p, s, self.scale, self.shift)[0].cpu().numpy()

    @torch.no_grad()
    def target_action(self, s2: torch.Tensor) -> torch.Tensor:
        """Target policy smoothing: a~ = actor_target(s') + clip(N(0, policy_noise), -noise_clip, noise_clip),
        clamped to the action bounds."""
        noise = torch.randn_like(s2[:, :self.low.shape[0]]) * self.policy_noise
        noise = torch.max(torch.min(noise, self.noise_clip), -self.noise_clip)
        a2 = actor_forward(self.actor_target.p, s2, self.scale, self.shift) + noise
        return torch.max(torch.min(a2, self.high), self.low)

    @torch.no_grad()
    def td_target(self, r: torch.Tensor, not_done: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        """y = r + discount * not_done * min_i Q_i'(s', a~): clipped double Q-learning."""
        sa2 = torch.cat((s2, self.target_action(s2)), 1)
        q_next = critic_forward(self.critic_target.p, sa2, 0)
        for c in range(1, self.n_critics):
            q_next = torch.min(q_next, critic_forward(self.critic_target.p, sa2, c))
        return r + self.cfg.discount * not_done * q_next

    def update(self, sa, s, a, r, not_done, s2):
        """One critic step; every policy_freq-th call also one actor step and the Polyak averages.
        Returns (critic_loss, actor_loss or None) as 0-d tensors, never synced to the host here."""
        y = self.td_target(r, not_done, s2)
        critic_loss = sum(F.mse_loss(critic_forward(self.critic.p, sa, c), y) for c in range(self.n_critics))
        self.critic.grad.zero_()
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        actor_loss = None
        if self.updates % self.cfg.policy_freq == 0:
            pi = actor_forward(self.actor.p, s, self.scale, self.shift)
            actor_loss = -critic_forward(self.critic.p, torch.cat((s, pi), 1), 0).mean()
            self.actor.grad.zero_()
            actor_loss.backward(inputs=self.actor.leaves())  # no weight gradients through the critic
            self.actor_opt.step()
            with torch.no_grad():
                self.critic_target.flat.lerp_(self.critic.flat, self.cfg.tau)
                self.actor_target.flat.lerp_(self.actor.flat, self.cfg.tau)
        return critic_loss.detach(), actor_loss

    # -- weights in and out: the TD3 author's file layout (models/<name>_actor.pth, ...)
    def save_models(self, prefix: str) -> None:
        atomic_torch_save({k: v.detach().cpu().clone() for k, v in self.actor.p.items()}, prefix + "_actor.pth")
        atomic_torch_save({k: v.detach().cpu().clone() for k, v in self.critic.p.items()}, prefix + "_critic.pth")
        atomic_torch_save(self.actor_opt.state_dict(), prefix + "_actor_optimizer.pth")
        atomic_torch_save(self.critic_opt.state_dict(), prefix + "_critic_optimizer.pth")

    def load_models(self, prefix: str) -> None:
        """Actor (and critics and optimizers where present); targets start as copies. Shapes must fit."""
        path = prefix + "_actor.pth"
        if not os.path.isfile(path):
            raise UsageError(f"--load_model: no actor file {path}")
        self._load_into(self.actor, _torch_load(path, "--load_model"), path)
        if os.path.isfile(prefix + "_critic.pth"):
            self._load_into(self.critic, _torch_load(prefix + "_critic.pth", "--load_model"), prefix + "_critic.pth")
        for opt, name in ((self.actor_opt, "_actor_optimizer.pth"), (self.critic_opt, "_critic_optimizer.pth")):
            if os.path.isfile(prefix + name):
                try:
                    opt.load_state_dict(_torch_load(prefix + name, "--load_model"))
                except (ValueError, KeyError, RuntimeError) as e:
                    raise UsageError(f"--load_model: {prefix + name} does not fit ({e})") from None
        self.actor_target.flat.copy_(self.actor.flat)
        self.critic_target.flat.copy_(self.critic.flat)

    @staticmethod
    def _load_into(params: FlatParams, tensors, path: str) -> None:
        if not isinstance(tensors, dict) or set(tensors) != set(params.p):
            raise UsageError(f"--load_model: {path} does not hold this network's parameters")
        for k, v in tensors.items():
            if tuple(v.shape) != params.shapes[k]:
                raise UsageError(f"--load_model: {path}: {k} has shape {tuple(v.shape)}, "
                                 f"this env needs {params.shapes[k]}")
        with torch.no_grad():
            for k, v in tensors.items():
                params.p[k].copy_(v)

    def state(self) -> dict:
        return {"actor": self.actor.flat.detach().cpu().clone(), "critic": self.critic.flat.detach().cpu().clone(),
                "actor_target": self.actor_target.flat.cpu().clone(),
                "critic_target": self.critic_target.flat.cpu().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "updates": self.updates}

    def load_state(self, st: dict) -> None:
        with torch.no_grad():
            for name in ("actor", "critic", "actor_target", "critic_target"):
                getattr(self, name).flat.copy_(st[name])
        self.actor_opt.load_state_dict(st["actor_opt"])
        self.critic_opt.load_state_dict(st["critic_opt"])
        self.updates = st["updates"]


# ============================================================================ evaluation
def evaluate(actor_flat: torch.Tensor, shapes: dict, env_id: str, seed: int, episodes: int,
             video: str = "", video_steps: int = 0) -> float:
    """Mean return of the deterministic actor (no noise) over `episodes` episodes of a fresh env seeded
    seed + 100. Depends only on its arguments, so it gives the same number in any process.
    With `video`, every VIDEO_EVERY-th frame of the first `video_steps` steps goes to a GIF."""
    actor = _views(actor_flat, shapes)  # the snapshot itself, viewed as the actor's tensors
    env, first_obs = fresh_env(env_id, seed + 100, render_mode="rgb_array" if video else None)
    low, high = (torch.as_tensor(b, dtype=torch.float32) for b in (env.action_space.low, env.action_space.high))
    scale, shift = (high - low) / 2, (high + low) / 2
    total, frames = 0.0, []
    with torch.no_grad():
        for ep in range(episodes):
            obs = first_obs if ep == 0 else env.reset()[0]
            done, steps = False, 0
            while not done and not (video and steps >= video_steps):
                if video and steps % VIDEO_EVERY == 0:
                    frames.append(env.render())
                steps += 1
                a = actor_forward(actor, torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0), scale, shift)
                obs, reward, terminated, truncated, _ = env.step(a[0].numpy())
                total += float(reward)
                done = terminated or truncated
    env.close()
    if video:
        write_gif(frames, video)
    return total / episodes


def _views(flat: torch.Tensor, shapes: dict) -> dict[str, torch.Tensor]:
    out, offset = {}, 0
    for name, shape in shapes.items():
        k = math.prod(shape)
        out[name] = flat[offset:offset + k].view(shape)
        offset += k
    return out


VIDEO_EVERY = 3  # Ant's step is 16.5 ms: every 3rd frame at 50 ms plays in real time


def write_gif(frames: list, path: str) -> None:
    from PIL import Image
    images = [Image.fromarray(f) for f in frames]
    atomic_write(path, lambda f: images[0].save(f, format="GIF", save_all=True, append_images=images[1:],
                                                duration=50, loop=0))


def _eval_worker_main(inbox, outbox, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and checkpoints
    configure_torch(1)  # as the parent computes (denormals flushed), so inline and worker agree
    while True:
        try:
            job = inbox.get(timeout=1.0)
        except queue.Empty:
            if os.getppid() != parent:  # the parent was SIGKILLed: nobody will ever send or read again
                return
            continue
        if job is None:
            return
        step = job[0]
        try:
            outbox.put((step, evaluate(*job[1:]), None))
        except BaseException as e:  # sent to the parent, which stops the run cleanly with it
            outbox.put((step, None, (_one_line(e), traceback.format_exc())))
            return


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:200]}" if text else type(e).__name__


class EvalWorker:
    """Evaluates actor snapshots in a child process, first in first out, while training goes on."""

    def __init__(self):
        ctx = mp.get_context("spawn")  # fork after torch has started threads can deadlock
        self.inbox, self.outbox = ctx.Queue(), ctx.Queue()
        self.proc = ctx.Process(target=_eval_worker_main, args=(self.inbox, self.outbox, os.getpid()), daemon=True)
        self.proc.start()

    def submit(self, step: int, flat: torch.Tensor, shapes: dict, env_id: str, seed: int, episodes: int):
        self.inbox.put((step, flat, shapes, env_id, seed, episodes))

    def results(self, block: bool = False) -> list[tuple[int, float]]:
        """Finished evaluations, in order; with block, wait for at least one. Called only while an
        evaluation is pending, so an empty queue and a dead worker mean it will never come."""
        out = []
        while True:
            try:
                out.append(self.outbox.get(timeout=5) if block and not out else self.outbox.get_nowait())
                continue
            except queue.Empty:
                if not out and not self.proc.is_alive():
                    out.append(self._last_words())
            if out or not block:
                break
        for step, _, failure in out:
            if failure is not None:
                raise EvalError(f"the evaluation of step {step} failed: {failure[0]}", failure[1])
        return [(step, avg) for step, avg, _ in out]

    def _last_words(self):
        """What a worker found dead sent before it exited (a failure report), or an EvalError."""
        try:
            return self.outbox.get(timeout=1)
        except queue.Empty:
            code = self.proc.exitcode
            how = f"exit code {code}" if code >= 0 else f"killed by signal {-code}" + (
                f" ({signal.Signals(-code).name})" if -code in set(signal.Signals) else "")
            raise EvalError(f"the evaluation worker process died ({how})") from None

    def close(self) -> None:
        if self.proc.is_alive():
            self.inbox.put(None)
            self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()


class InlineEvaluator:
    """The same interface, evaluating at submit time in this process (--no-async_eval)."""

    def __init__(self):
        self.done: list[tuple[int, float]] = []

    def submit(self, step, flat, shapes, env_id, seed, episodes):
        try:
            self.done.append((step, evaluate(flat, shapes, env_id, seed, episodes)))
        except Exception as e:
            raise EvalError(f"the evaluation of step {step} failed: {_one_line(e)}", traceback.format_exc()) from None

    def results(self, block: bool = False):
        out, self.done = self.done, []
        return out

    def close(self):
        pass


# ============================================================================ checkpoint
def _fsync_dir(folder: str) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str, write) -> None:
    """Write through `write(file)` to a temp file beside `path`, fsync, rename: a kill at any instant
    leaves the old file or the new one, never a torn one."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def atomic_torch_save(obj, path: str) -> None:
    atomic_write(path, lambda f: torch.save(obj, f))


def _torch_load(path: str, what: str):
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # truncated, corrupted or not a torch file at all
        raise UsageError(f"{what}: cannot read {path} ({type(e).__name__}: {str(e).splitlines()[0][:120]})") from None


class RunPaths:
    """The files of one run under --out, laid out as the TD3 author's reference does."""

    def __init__(self, cfg: Config):
        name = run_name(cfg)
        self.results = os.path.join(cfg.out, "results")
        self.csv = os.path.join(self.results, name + ".csv")
        self.npy = os.path.join(self.results, name + ".npy")
        self.log = os.path.join(self.results, name + ".log")
        self.models = os.path.join(cfg.out, "models")
        self.model_prefix = os.path.join(self.models, name)
        self.ckpt_dir = os.path.join(cfg.out, "checkpoints", name)
        self.state = os.path.join(self.ckpt_dir, "state.pt")
        self.chunks = os.path.join(self.ckpt_dir, "buffer")

    def chunk(self, start: int, stop: int) -> str:
        return os.path.join(self.chunks, f"{start:012d}-{stop:012d}.npy")

    def existing(self) -> list[str]:
        return [p for p in (self.state, self.csv, self.log) if os.path.exists(p)]

    def stopped_before_first_checkpoint(self) -> bool:
        """A run killed in its first seconds (the first checkpoint is written at step 0, before the CSV)
        leaves only a log of '#' header lines: nothing trained, nothing to lose by starting again."""
        if os.path.exists(self.state) or os.path.exists(self.csv) or not os.path.isfile(self.log):
            return False
        with open(self.log, errors="replace") as f:
            return all(line.startswith("#") for line in f)


def read_checkpoint(path: str) -> dict:
    st = _torch_load(path, "--resume")
    if not isinstance(st, dict) or st.get("format") != CHECKPOINT_FORMAT:
        raise UsageError(f"--resume: {path} is not a td3_ant.py checkpoint")
    return st


# ============================================================================ training loop
STRUCTURAL = ("env", "seed", "policy", "twin", "hidden", "buffer_size")


class Trainer:
    """Owns everything a run is (agent, buffer, counters, evaluation history, RNGs, log), so that one
    checkpoint captures it and a resumed run continues exactly as if it had never stopped."""

    def __init__(self, cfg: Config, device: torch.device, resume_state: dict | None = None):
        self.cfg, self.device, self.paths = cfg, device, RunPaths(cfg)
        probe = make_env(cfg.env)
        self.obs_dim = int(np.prod(probe.observation_space.shape))
        self.act_dim = int(np.prod(probe.action_space.shape))
        self.low = probe.action_space.low.astype(np.float32)
        self.high = probe.action_space.high.astype(np.float32)
        probe.close()
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)  # exploration noise, random actions, episode seeds
        self.agent = TD3(self.obs_dim, self.act_dim, self.low, self.high, cfg, device)
        self.buffer = ReplayBuffer(self.obs_dim, self.act_dim, cfg.buffer_size, device)
        self.t = 0                # environment steps done
        self.episode_num = 0      # episodes finished
        self.history: list[tuple[int, float, float]] = []   # (timesteps, avg_reward, wall_seconds)
        self.pending: dict[int, tuple[torch.Tensor, float]] = {}  # eval step -> (actor snapshot, wall)
        self.held: list[tuple[int, str]] = []                # log lines waiting for a pending evaluation
        self.saved_count = 0      # transitions already in buffer chunks on disk
        self.chunks: list[tuple[int, int]] = []
        self.elapsed_before = 0.0  # wall seconds of earlier sessions of this run
        self.loss_ring = torch.zeros((1000, 2), device=device)  # (critic, actor) loss of recent updates
        self.ring_checked = 0
        self.env = None
        self.stop_signal = None
        self.header_note = ""     # a note for the log after its header, if main has something to say
        self.resumed: dict | None = None  # log offset, threads and max_timesteps of the checkpoint resumed from
        if resume_state is not None:
            self._restore(resume_state)
        elif cfg.load_model:
            self.agent.load_models(self.paths.model_prefix if cfg.load_model == "default" else
                                   _model_prefix(cfg.load_model))

    # -- time and log
    def elapsed(self) -> float:
        return self.elapsed_before + time.perf_counter() - self._t0

    def log(self, text: str, step: int | None = None) -> None:
        """Lines are printed and appended to the run's log in step order: a line for a step after a
        pending evaluation waits until that evaluation's block is out."""
        if step is not None and self.pending and step > min(self.pending):
            self.held.append((step, text))
            return
        print(text, flush=True)
        self._logf.write(text + "\n")
        self._logf.flush()

    def _open_log(self, offset: int | None) -> None:
        os.makedirs(self.paths.results, exist_ok=True)
        if offset is None:
            self._logf = open(self.paths.log, "w")
        else:
            self._logf = open(self.paths.log, "r+")
            self._logf.truncate(offset)  # drop what the killed session printed after its checkpoint
            self._logf.seek(offset)

    # -- episodes
    def start_episode(self, fresh: bool) -> None:
        """A reused pybullet env is not bit-identical to a fresh one after reset(seed), so the env is
        rebuilt right after every checkpoint: a resumed run starts from exactly the same env state."""
        seed = int(self.rng.integers(2**31))
        if fresh or self.env is None:
            if self.env is not None:
                self.env.close()
            self.env, self.obs = fresh_env(self.cfg.env, seed)
        else:
            self.obs, _ = self.env.reset(seed=seed)
        self.episode_reward = 0.0

    def explore_action(self) -> np.ndarray:
        if self.t < self.cfg.start_timesteps:
            return self.rng.uniform(self.low, self.high).astype(np.float32)
        action = self.agent.act(self.obs)
        if not np.isfinite(action).all():  # diverged weights: name the loss that went first
            self.check_finite()
            raise DivergedError(f"non-finite action at step {self.t + 1}; the last good checkpoint is kept in "
                                f"{self.paths.ckpt_dir}")
        noise = self.rng.normal(0.0, self.cfg.expl_noise * (self.high - self.low) / 2)
        return (action + noise).clip(self.low, self.high).astype(np.float32)

    # -- evaluation bookkeeping
    def launch_eval(self) -> None:
        self.check_finite()  # never evaluate or save diverged weights
        snapshot = self.agent.actor.flat.detach().cpu().clone()
        self.pending[self.t] = (snapshot, self.elapsed())
        self.evaluator.submit(self.t, snapshot, self.agent.actor.shapes, self.cfg.env, self.cfg.seed,
                              self.cfg.eval_episodes)
        if self.cfg.save_model:
            os.makedirs(self.paths.models, exist_ok=True)
            self.agent.save_models(self.paths.model_prefix)

    def collect_evals(self, block: bool = False) -> None:
        for step, avg in self.evaluator.results(block=block):
            _, wall = self.pending.pop(step)
            self.history.append((step, avg, wall))
            self.write_results()
            self._print_eval(step, avg, wall)

    def _print_eval(self, step: int, avg: float, wall: float) -> None:
        prev_step, prev_wall = next(((h[0], h[2]) for h in reversed(self.history[:-1])), (0, 0.0))
        rate = (step - prev_step) / max(wall - prev_wall, 1e-9) if step > prev_step else 0.0
        eta = (self.cfg.max_timesteps - step) / rate if rate > 0 else float("nan")
        bar = "-" * 39
        for text in (bar, f"Average Reward over the Evaluation Step: {avg:.6f}", bar,
                     f"Progress: {step}/{self.cfg.max_timesteps} steps ({100 * step / self.cfg.max_timesteps:.1f}%)"
                     f" | elapsed {_hms(wall)} | {rate:.0f} steps/s | ETA {_hms(eta)}"):
            self.log(text)
        ready = [h for h in self.held if not self.pending or h[0] <= min(self.pending)]
        self.held = [h for h in self.held if h not in ready]
        for s, text in ready:
            self.log(text, s)

    def write_results(self) -> None:
        rows = "".join(f"{s},{r!r},{w:.3f}\n" for s, r, w in self.history)
        atomic_write(self.paths.csv, lambda f: f.write(("timesteps,avg_reward,wall_seconds\n" + rows).encode()))
        atomic_write(self.paths.npy, lambda f: np.save(f, np.array([r for _, r, _ in self.history])))

    # -- divergence guard: losses are checked in bulk, never synced per update
    def check_finite(self) -> None:
        """Called at least every len(loss_ring) updates, so every unchecked update is still in the ring."""
        first, stop = self.ring_checked, self.agent.updates
        if stop <= first:
            return
        bad = ~torch.isfinite(self.loss_ring[torch.arange(first, stop) % len(self.loss_ring)])
        if bool(bad.any()):
            i = int(bad.any(1).nonzero()[0])
            which = "critic" if bool(bad[i, 0]) else "actor"
            raise DivergedError(f"non-finite {which} loss at step {self.cfg.start_timesteps + first + i + 1}; "
                                f"the last good checkpoint is kept in {self.paths.ckpt_dir}")
        self.ring_checked = stop

    # -- checkpoint
    def save_checkpoint(self) -> float:
        """Buffer rows since the last save go to a new chunk file; then one small state file is renamed
        into place; then chunks no longer needed are removed. Cost grows with the rows since the last save,
        not with the buffer."""
        self.check_finite()
        t0 = time.perf_counter()
        self._write_checkpoint()
        return time.perf_counter() - t0

    def _write_checkpoint(self) -> None:
        os.makedirs(self.paths.chunks, exist_ok=True)
        if self.buffer.count > self.saved_count:
            rows = self.buffer.rows_of(self.saved_count, self.buffer.count)
            start = self.buffer.count - len(rows)
            atomic_write(self.paths.chunk(start, self.buffer.count), lambda f: np.save(f, rows))
            self.chunks.append((start, self.buffer.count))
        keep_from = self.buffer.count - self.buffer.capacity
        self.chunks = [c for c in self.chunks if c[1] > keep_from]
        state = {
            "format": CHECKPOINT_FORMAT, "config": dataclasses.asdict(self.cfg), "t": self.t,
            "episode_num": self.episode_num, "agent": self.agent.state(),
            "buffer_count": self.buffer.count, "chunks": list(self.chunks),
            "history": list(self.history), "pending": dict(self.pending), "held": list(self.held),
            "rng": {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state(),
                    "cuda": torch.cuda.get_rng_state_all() if self.device.type == "cuda" else None},
            "elapsed": self.elapsed(), "log_offset": self._logf.tell(), "threads": torch.get_num_threads(),
            "ring_checked": self.ring_checked, "version": torch.__version__,
        }
        atomic_torch_save(state, self.paths.state)
        self.saved_count = self.buffer.count
        wanted = {os.path.basename(self.paths.chunk(*c)) for c in self.chunks}
        for name in os.listdir(self.paths.chunks):
            if name not in wanted:
                os.unlink(os.path.join(self.paths.chunks, name))

    def _restore(self, st: dict) -> None:
        try:
            self.agent.load_state(st["agent"])
            self.t, self.episode_num = st["t"], st["episode_num"]
            self.history, self.pending, self.held = list(st["history"]), dict(st["pending"]), list(st["held"])
            self.rng.bit_generator.state = st["rng"]["numpy"]
            torch.set_rng_state(st["rng"]["torch"])
            if st["rng"]["cuda"] is not None and self.device.type == "cuda":
                torch.cuda.set_rng_state_all(st["rng"]["cuda"])
            self.elapsed_before, self.ring_checked = st["elapsed"], st["ring_checked"]
            for start, stop in st["chunks"]:
                path = self.paths.chunk(start, stop)
                rows = np.load(path)
                if rows.shape != (stop - start, self.buffer.width):
                    raise ValueError(f"{path} holds {rows.shape}, expected {(stop - start, self.buffer.width)}")
                self.buffer.put_rows(start, rows)
            self.buffer.count = self.saved_count = st["buffer_count"]
            self.chunks = [tuple(c) for c in st["chunks"]]
            self.resumed = {"log_offset": st["log_offset"], "threads": st["threads"],
                            "max_timesteps": st["config"]["max_timesteps"]}
        except UsageError:
            raise
        except Exception as e:
            raise UsageError(f"--resume: checkpoint {self.paths.state} is damaged or incomplete "
                             f"({type(e).__name__}: {str(e).splitlines()[0][:150] if str(e) else ''})") from None

    # -- the loop
    def train(self) -> int:
        cfg = self.cfg
        resumed = self.resumed
        self._t0 = time.perf_counter()
        self._open_log(resumed["log_offset"] if resumed else None)
        self._install_signal_handlers()
        self.evaluator = EvalWorker() if cfg.async_eval else InlineEvaluator()
        try:
            if resumed:
                self.log(f"# resumed at step {self.t} from {self.paths.state}"
                         + (f"; extending the run from {resumed['max_timesteps']} to {cfg.max_timesteps} steps"
                            if resumed["max_timesteps"] != cfg.max_timesteps else "")
                         + (f" (checkpoint made with {resumed['threads']} threads, now {torch.get_num_threads()}:"
                            " not bit-identical)" if resumed["threads"] != torch.get_num_threads() else ""))
                for step, (snapshot, _) in sorted(self.pending.items()):
                    self.evaluator.submit(step, snapshot, self.agent.actor.shapes, cfg.env, cfg.seed,
                                          cfg.eval_episodes)
            else:
                self._log_header()
                if self.header_note:
                    self.log(self.header_note)
                self.launch_eval()           # the untrained policy, as the reference does
                self.save_checkpoint()
            self.write_results()
            self._loop()
            while self.pending:
                self.collect_evals(block=True)
            secs = self.save_checkpoint()
            self.log(f"# finished {self.t} steps in {_hms(self.elapsed())}; checkpoint saved in {secs:.2f} s")
            return 0
        except _Interrupted as e:
            self.collect_evals()
            secs = self.save_checkpoint()
            self.log(f"# stopped by {e.name} at step {self.t}; checkpoint saved in {secs:.2f} s. "
                     f"Continue with: python td3_ant.py --out {cfg.out} --env {cfg.env} --seed {cfg.seed}"
                     f"{'' if cfg.policy == 'TD3' else ' --policy ' + cfg.policy} --resume")
            return 128 + e.signum
        except EvalError as e:  # the traceback goes to the log, one line to stderr (main)
            for line in (e.args[1] if len(e.args) > 1 else "").splitlines():
                self.log("# " + line)
            raise
        finally:
            self.evaluator.close()
            if self.env is not None:
                self.env.close()
            self._logf.close()

    def _loop(self) -> None:
        cfg, agent, buffer = self.cfg, self.agent, self.buffer
        checkpoint_due = False
        self.start_episode(fresh=True)
        while self.t < cfg.max_timesteps:
            if self.stop_signal is not None:
                raise _Interrupted(self.stop_signal)
            action = self.explore_action()
            next_obs, reward, terminated, truncated, _ = self.env.step(action)
            # a time-limit end is not a real end: bootstrap through it (not_done = 1)
            buffer.add(self.obs, action, reward, 0.0 if terminated else 1.0, next_obs)
            self.obs = next_obs
            self.episode_reward += float(reward)
            self.t += 1
            if self.t > cfg.start_timesteps:
                critic_loss, actor_loss = agent.update(*buffer.sample(cfg.batch_size))
                slot = self.loss_ring[(agent.updates - 1) % len(self.loss_ring)]
                slot[0].copy_(critic_loss)
                if actor_loss is not None:
                    slot[1].copy_(actor_loss.detach())
                if agent.updates - self.ring_checked >= len(self.loss_ring):
                    self.check_finite()
            if terminated or truncated:
                self.episode_num += 1
                self.log(f"Total Timesteps: {self.t} Episode Num: {self.episode_num} "
                         f"Reward: {self.episode_reward:.6f}", self.t)
            if self.t % cfg.eval_freq == 0:
                self.launch_eval()
                checkpoint_due = True
            if self.pending:
                self.collect_evals()
            if terminated or truncated:
                saving = checkpoint_due and self.t < cfg.max_timesteps
                if saving:
                    secs = self.save_checkpoint()
                    self.log(f"# checkpoint at step {self.t} saved in {secs:.3f} s", self.t)
                    checkpoint_due = False
                self.start_episode(fresh=saving)

    def _log_header(self) -> None:
        cfg = self.cfg
        with open(os.path.abspath(__file__), "rb") as f:
            script = hashlib.sha256(f.read()).hexdigest()[:12]
        self.log(f"# td3_ant.py (sha256 {script}) {run_name(cfg)}: torch {torch.__version__}, "
                 f"{torch.get_num_threads()} threads, device {self.device}, obs {self.obs_dim}, act {self.act_dim}")
        self.log("# " + " ".join(f"{k}={v}" for k, v in dataclasses.asdict(cfg).items()
                                 if k not in ("resume", "eval_only", "video", "video_steps")))

    def _install_signal_handlers(self) -> None:
        def handler(signum, _frame):
            self.stop_signal = signum
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, handler)


class _Interrupted(Exception):
    def __init__(self, signum: int):
        self.signum, self.name = signum, signal.Signals(signum).name


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _model_prefix(path: str) -> str:
    return path[:-len("_actor.pth")] if path.endswith("_actor.pth") else path


# ============================================================================ CLI
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2: no usage dump
        sys.stderr.write(f"td3_ant.py: error: {message}\n")
        sys.exit(2)


def _count(text: str) -> int:
    """An integer count in the paper's notation too: 5e5, 1e4, 100."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value != int(value):
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}")
    return int(value)


def _real(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(description=__doc__.split("\n\n")[0])
    for f in dataclasses.fields(Config):
        shown = "" if f.default is None else f" (default: {' '.join(map(str, f.default)) if f.name == 'hidden' else f.default})"
        kw = {"help": f.metadata["help"] + shown, "default": argparse.SUPPRESS}
        if f.type in ("bool", bool):
            kw["action"] = argparse.BooleanOptionalAction
        elif f.name == "hidden":
            kw.update(type=_count, nargs=2, metavar=("H1", "H2"))
        else:
            kw["type"] = {"int": _count, "float": _real}.get(str(f.type), str)
            if "choices" in f.metadata:
                kw["choices"] = f.metadata["choices"]
        parser.add_argument(f"--{f.name}", **kw)
    return parser


def config_from_args(argv: list[str]) -> tuple[Config, dict]:
    """The config, and the options the user gave explicitly (name -> value)."""
    given = vars(build_parser().parse_args(argv))
    if "hidden" in given:
        given["hidden"] = tuple(given["hidden"])
    values = {f.name: f.default for f in dataclasses.fields(Config)}
    values.update(given)
    for name, value in PRESETS[values["policy"]].items():
        if values[name] is None:
            values[name] = value
    return Config(**values), given


def config_for_resume(cfg: Config, given: dict, st: dict) -> Config:
    """The checkpoint's config; what the user gave must agree with it, except runtime options and a
    larger --max_timesteps. Options not given are taken from the checkpoint."""
    saved = st.get("config")
    if not isinstance(saved, dict):
        raise UsageError("--resume: the checkpoint has no config")
    saved = dict(saved, hidden=tuple(saved["hidden"]))
    runtime = {f.name for f in dataclasses.fields(Config) if f.metadata.get("runtime")}
    for name, value in given.items():  # what is not given comes from the checkpoint
        if name in STRUCTURAL and value != saved[name]:
            raise UsageError(f"--resume: --{name} is {value!r} but the run under --out was made with "
                             f"{saved[name]!r}")
        if name in runtime or name in STRUCTURAL or name == "max_timesteps":
            continue
        if value != saved[name]:
            raise UsageError(f"--resume: --{name} {value!r} differs from the run's {saved[name]!r} "
                             "(only --max_timesteps may grow on resume)")
    if cfg.max_timesteps < saved["max_timesteps"] and "max_timesteps" in given:
        raise UsageError(f"--resume: --max_timesteps {cfg.max_timesteps} is below the run's {saved['max_timesteps']}")
    merged = dict(saved, **{k: getattr(cfg, k) for k in runtime})
    merged["max_timesteps"] = cfg.max_timesteps if "max_timesteps" in given else saved["max_timesteps"]
    return Config(**merged)


def other_runs_hint(cfg: Config) -> str:
    """Name what differs when --out holds a run of another env, seed or policy."""
    folder = os.path.join(cfg.out, "checkpoints")
    for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else []:
        try:
            saved = read_checkpoint(os.path.join(folder, name, "state.pt"))["config"]
        except (UsageError, KeyError):
            continue
        diffs = [f"--{k} {saved[k]}, not {getattr(cfg, k)}" for k in ("env", "seed", "policy") if saved[k] != getattr(cfg, k)]
        return f"; --out holds the run {name} ({'; '.join(diffs)})"
    return ""


def configure_torch(threads: int) -> None:
    """Thread count (part of what makes a log reproducible) and flush-to-zero: trained weights and Adam's
    second moments accumulate denormal floats, which made the CPU update ~1.9x slower (7.9 vs 4.2 ms on an
    unflushed run's state at step 110k, measured when this was added); flushing values below 1.2e-38 to
    zero changes nothing a TD3 run can notice."""
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def main(argv: list[str] | None = None) -> int:
    try:
        cfg, given = config_from_args(sys.argv[1:] if argv is None else argv)
        paths = RunPaths(cfg)
        st = None
        if cfg.resume and not cfg.eval_only:
            if not os.path.isfile(paths.state):
                raise UsageError(f"--resume: no checkpoint at {paths.state}" + (
                    ": the run there stopped before its first checkpoint, nothing was trained; start it again "
                    "without --resume" if paths.stopped_before_first_checkpoint() else other_runs_hint(cfg)))
            st = read_checkpoint(paths.state)
            cfg = config_for_resume(cfg, given, st)
        validate(cfg)
        configure_torch(cfg.threads)
        device = pick_device(cfg.device)
        if cfg.eval_only:
            return eval_only(cfg, device)
        if st is not None:
            trainer = Trainer(cfg, device, resume_state=st)
            if trainer.t >= cfg.max_timesteps and not trainer.pending:
                print(f"td3_ant.py: the run under {cfg.out} already has {trainer.t} steps; "
                      "pass a larger --max_timesteps to extend it")
                return 0
        else:
            restart = paths.stopped_before_first_checkpoint()
            if paths.existing() and not restart:
                raise UsageError(f"a run already exists under --out {cfg.out} ({paths.existing()[0]}): "
                                 "continue it with --resume, or choose another --out")
            make_env(cfg.env).close()  # a bad env id fails here, before any file is written
            trainer = Trainer(cfg, device)
            if restart:
                trainer.header_note = "# started again: the run here had stopped before its first checkpoint"
        return trainer.train()
    except UsageError as e:
        sys.stderr.write(f"td3_ant.py: error: {e}\n")
        return 2
    except DivergedError as e:
        sys.stderr.write(f"td3_ant.py: diverged: {e}\n")
        return 3
    except EvalError as e:
        sys.stderr.write(f"td3_ant.py: error: {e.args[0]}; the last checkpoint is kept in {RunPaths(cfg).ckpt_dir}: "
                         "continue with --resume (the evaluation runs again)\n")
        return 1
    except OSError as e:  # the disk refused a write: every write is atomic, so the last checkpoint is intact
        sys.stderr.write(f"td3_ant.py: error: cannot write under --out: {e}; the last checkpoint there is kept\n")
        return 1


def eval_only(cfg: Config, device: torch.device) -> int:
    probe = make_env(cfg.env)
    agent = TD3(int(np.prod(probe.observation_space.shape)), int(np.prod(probe.action_space.shape)),
                probe.action_space.low, probe.action_space.high, cfg, device)
    probe.close()
    prefix = RunPaths(cfg).model_prefix if cfg.load_model == "default" else _model_prefix(cfg.load_model)
    agent.load_models(prefix)
    if cfg.video and not os.path.isdir(os.path.dirname(os.path.abspath(cfg.video))):
        raise UsageError(f"--video: folder of {cfg.video} does not exist")
    episodes = 1 if cfg.video else cfg.eval_episodes
    avg = evaluate(agent.actor.flat.detach().cpu(), agent.actor.shapes, cfg.env, cfg.seed, episodes, cfg.video,
                   cfg.video_steps)
    if cfg.video:
        print(f"Return of the rendered episode: {avg:.6f} (at most {cfg.video_steps} steps, video {cfg.video})")
    else:
        print(f"Average Reward over the Evaluation Step: {avg:.6f} ({episodes} episodes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
