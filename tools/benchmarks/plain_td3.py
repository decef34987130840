"""TD3 written the straightforward way, as the TD3 author's reference writes it: nn.Module networks, two
critic modules, torch.optim.Adam with its defaults, a Python loop per parameter for the Polyak update,
and a batch sampled with numpy and turned into tensors at every update.

It is the baseline of tools/benchmarks/bench.py and peers.py and the reference of tests/test_faithful.py;
td3_ant.py does not use it; it imports td3_ant's Batch, so its importer puts the repository's root on
sys.path.
"""

import copy

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from td3_ant import Batch


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim, max_action, hidden=(400, 300)):
        super().__init__()
        self.l1, self.l2, self.l3 = (
            nn.Linear(obs_dim, hidden[0]),
            nn.Linear(*hidden),
            nn.Linear(hidden[1], act_dim),
        )
        self.max_action = max_action

    def forward(self, s):
        return self.max_action * torch.tanh(self.l3(F.relu(self.l2(F.relu(self.l1(s))))))


class Critic(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden=(400, 300)):
        super().__init__()
        self.l1 = nn.Linear(obs_dim + act_dim, hidden[0])
        self.l2, self.l3 = nn.Linear(*hidden), nn.Linear(hidden[1], 1)

    def forward(self, s, a):
        return self.l3(F.relu(self.l2(F.relu(self.l1(torch.cat([s, a], 1))))))


class PlainTD3:
    def __init__(
        self,
        obs_dim,
        act_dim,
        max_action=1.0,
        discount=0.99,
        tau=0.005,
        policy_noise=0.2,
        noise_clip=0.5,
        policy_freq=2,
        lr=1e-3,
        hidden=(400, 300),
    ):
        self.actor = Actor(obs_dim, act_dim, max_action, hidden)
        self.critic1, self.critic2 = Critic(obs_dim, act_dim, hidden), Critic(obs_dim, act_dim, hidden)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic1_target, self.critic2_target = copy.deepcopy(self.critic1), copy.deepcopy(self.critic2)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic_optimizer = torch.optim.Adam(
            list(self.critic1.parameters()) + list(self.critic2.parameters()), lr=lr
        )
        self.max_action, self.discount, self.tau = max_action, discount, tau
        self.policy_noise, self.noise_clip, self.policy_freq = policy_noise, noise_clip, policy_freq
        self.total_it = 0

    def train_on(self, batch, noise=None):
        """One update on a batch (td3_ant.Batch: s, a, r, not_done, s2); `noise` replaces the sampled target
        noise if given."""
        s, a, r, not_done, s2 = batch
        self.total_it += 1
        with torch.no_grad():
            if noise is None:
                noise = torch.randn_like(a) * self.policy_noise
            noise = noise.clamp(-self.noise_clip, self.noise_clip)
            a2 = (self.actor_target(s2) + noise).clamp(-self.max_action, self.max_action)
            q_next = torch.min(self.critic1_target(s2, a2), self.critic2_target(s2, a2))
            y = r + not_done * self.discount * q_next
        critic_loss = F.mse_loss(self.critic1(s, a), y) + F.mse_loss(self.critic2(s, a), y)
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        if self.total_it % self.policy_freq == 0:
            actor_loss = -self.critic1(s, self.actor(s)).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            for net, target in (
                (self.critic1, self.critic1_target),
                (self.critic2, self.critic2_target),
                (self.actor, self.actor_target),
            ):
                for p, tp in zip(net.parameters(), target.parameters()):
                    tp.data.copy_(self.tau * p.data + (1 - self.tau) * tp.data)


class NumpyBuffer:
    """The reference's replay buffer: numpy arrays, sampled with numpy, converted at every update."""

    def __init__(self, obs_dim, act_dim, capacity):
        self.s, self.a = np.zeros((capacity, obs_dim), np.float32), np.zeros((capacity, act_dim), np.float32)
        self.s2, self.r, self.nd = (
            np.zeros_like(self.s),
            np.zeros((capacity, 1), np.float32),
            np.zeros((capacity, 1), np.float32),
        )
        self.size = 0

    def add(self, s, a, r, not_done, s2):
        k = self.size % len(self.s)
        self.s[k], self.a[k], self.r[k], self.nd[k], self.s2[k] = s, a, r, not_done, s2
        self.size += 1

    def fill_random(self, n, rng):
        for x in (self.s, self.a, self.s2, self.r, self.nd):
            x[:n] = rng.standard_normal(x[:n].shape)
        self.size = n

    def sample(self, batch_size):
        i = np.random.randint(0, min(self.size, len(self.s)), size=batch_size)
        return Batch(*(torch.FloatTensor(x[i]) for x in (self.s, self.a, self.r, self.nd, self.s2)))
