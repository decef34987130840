"""td3_ant's fast update computes what the straightforward TD3 computes (tools/benchmarks/plain_td3.py)."""

import numpy as np
import torch

import td3_ant
from plain_td3 import PlainTD3


def test_fast_update_matches_the_plain_reference_weight_for_weight():
    torch.manual_seed(1)
    plain = PlainTD3(28, 8)  # the paper's sizes: 400-300, batch 100, Adam lr 1e-3, policy_freq 2
    cfg = td3_ant.Config()
    fast = td3_ant.TD3(28, 8, -np.ones(8), np.ones(8), cfg)
    with torch.no_grad():  # the same initial weights: critic1 is CRITICS[0], critic2 CRITICS[1]
        for k, v in plain.actor.state_dict().items():
            fast.actor.params[k].copy_(v)
        for names, critic in zip(td3_ant.CRITICS, (plain.critic1, plain.critic2)):
            for k, v in critic.state_dict().items():
                layer, kind = k.split(".")
                fast.critic.params[f"{names[int(layer[1]) - 1]}.{kind}"].copy_(v)
        fast.actor_target.flat.copy_(fast.actor.flat)
        fast.critic_target.flat.copy_(fast.critic.flat)
    initial = {name: getattr(fast, name).flat.clone() for name in ("actor_target", "critic_target")}
    gen = torch.Generator().manual_seed(2)
    for u in range(7):  # three delayed actor steps among them
        s, a, s2 = (
            torch.randn(100, 28, generator=gen),
            torch.rand(100, 8, generator=gen) * 2 - 1,
            torch.randn(100, 28, generator=gen),
        )
        r, nd = torch.randn(100, 1, generator=gen), (torch.rand(100, 1, generator=gen) > 0.1).float()
        torch.manual_seed(100 + u)  # both draw the target noise as randn_like(a) * 0.2 from this seed
        plain.train_on(td3_ant.Batch(s, a, r, nd, s2))
        torch.manual_seed(100 + u)
        fast.update(td3_ant.Batch(s, a, r, nd, s2))

    def close(mine, module_params):
        ref = torch.cat([p.detach().reshape(-1) for p in module_params])
        torch.testing.assert_close(mine, ref, rtol=0, atol=1e-5)

    def moved_alike(name, module_params):
        """A target moves ~5e-6 per Polyak step: compare its displacement, to 1e-7 (a tau off by 2% fails)."""
        ref = torch.cat([p.detach().reshape(-1) for p in module_params]) - initial[name]
        mine = getattr(fast, name).flat - initial[name]
        torch.testing.assert_close(mine, ref, rtol=0, atol=1e-7)
        assert ref.abs().max() > 1e-6  # it did move

    close(fast.actor.flat, plain.actor.parameters())
    close(fast.critic.flat, [*plain.critic1.parameters(), *plain.critic2.parameters()])
    moved_alike("actor_target", plain.actor_target.parameters())
    moved_alike("critic_target", [*plain.critic1_target.parameters(), *plain.critic2_target.parameters()])
