"""The TD3 update's math on tiny hand-made networks and batches, and the replay buffer's ring."""

import numpy as np
import pytest
import torch

import td3_ant


def tiny_agent(**kw):
    cfg = td3_ant.Config(**{"twin": True, "policy_noise": 0.2, "policy_freq": 2, "hidden": (4, 3), **kw})
    torch.manual_seed(0)
    return td3_ant.TD3(2, 1, np.array([-1.0]), np.array([1.0]), cfg)


def set_constant(params, value, n=None):
    """Every critic (or the actor) outputs a constant: zero weights, last bias = value (per critic)."""
    with torch.no_grad():
        params.flat.zero_()
        last = sorted(k for k in params.params if k.endswith(".bias"))
        heads = [k for k in last if k.startswith(("l3.", "l6."))]
        for k, v in zip(heads, value if isinstance(value, (list, tuple)) else [value] * len(heads)):
            params.params[k].fill_(v)


def batch(n=8, r=0.0, not_done=1.0):
    return torch.full((n, 1), r), torch.full((n, 1), not_done), torch.randn(n, 2)


@pytest.mark.parametrize("q1, q2", [(3.0, 5.0), (5.0, 3.0), (-2.0, 7.0)])
def test_target_takes_the_minimum_of_the_twin_targets(q1, q2):
    agent = tiny_agent(discount=0.5)
    set_constant(agent.critic_target, [q1, q2])
    y = agent.td_target(*batch(r=1.0))
    torch.testing.assert_close(y, torch.full((8, 1), 1.0 + 0.5 * min(q1, q2)))


def test_one_critic_without_twin():
    agent = tiny_agent(twin=False, discount=0.5)
    assert agent.n_critics == 1 and set(agent.critic.params) == {
        f"l{i}.{k}" for i in (1, 2, 3) for k in ("weight", "bias")
    }
    set_constant(agent.critic_target, 4.0)
    torch.testing.assert_close(agent.td_target(*batch(r=1.0)), torch.full((8, 1), 3.0))


def test_not_done_zero_cuts_the_bootstrap():
    agent = tiny_agent()
    set_constant(agent.critic_target, [10.0, 20.0])
    torch.testing.assert_close(agent.td_target(*batch(r=2.5, not_done=0.0)), torch.full((8, 1), 2.5))


def test_target_noise_is_clipped_and_the_target_action_clamped():
    agent = tiny_agent(policy_noise=100.0, noise_clip=0.5)
    set_constant(agent.actor_target, 0.0)  # actor_target(s') = tanh(0) = 0: a~ is the clipped noise
    a2 = agent.target_action(torch.randn(4000, 2))
    assert a2.min().item() == -0.5 and a2.max().item() == 0.5
    set_constant(agent.actor_target, 3.0)  # tanh(3) = 0.995: + noise up to 0.5 must be clamped to 1
    a2 = agent.target_action(torch.randn(4000, 2))
    assert a2.max().item() == 1.0 and a2.min().item() == pytest.approx(np.tanh(3.0) - 0.5, abs=1e-6)


def test_noise_and_bounds_scale_with_an_asymmetric_action_space():
    cfg = td3_ant.Config(twin=True, policy_noise=100.0, policy_freq=2, hidden=(4, 3), noise_clip=0.5)
    agent = td3_ant.TD3(2, 1, np.array([0.0]), np.array([4.0]), cfg)  # scale 2, centre 2
    set_constant(agent.actor_target, 0.0)
    a2 = agent.target_action(torch.randn(4000, 2))
    assert a2.min().item() == 1.0 and a2.max().item() == 3.0  # 2 -+ noise_clip * scale


def flats(agent):
    return {
        name: getattr(agent, name).flat.clone()
        for name in ("actor", "critic", "actor_target", "critic_target")
    }


def test_actor_and_targets_change_only_every_policy_freq_th_update_critics_every_update():
    agent = tiny_agent(policy_freq=3)
    buf = td3_ant.ReplayBuffer(2, 1, 64)
    buf.rows[:] = torch.randn(buf.rows.shape)
    buf.count = 64
    for u in range(1, 7):
        before = flats(agent)
        actor_loss = agent.update(buf.sample(16)).get("actor_loss")
        after = flats(agent)
        assert not torch.equal(before["critic"], after["critic"]), u
        delayed = u % 3 == 0
        assert (actor_loss is not None) == delayed
        for name in ("actor", "actor_target", "critic_target"):
            assert torch.equal(before[name], after[name]) != delayed, (u, name)


def test_polyak_moves_each_target_exactly_by_tau():
    agent = tiny_agent(policy_freq=1, tau=0.25)
    buf = td3_ant.ReplayBuffer(2, 1, 64)
    buf.rows[:] = torch.randn(buf.rows.shape)
    buf.count = 64
    before = flats(agent)
    agent.update(buf.sample(16))
    after = flats(agent)
    for net in ("actor", "critic"):
        expected = before[net + "_target"] + 0.25 * (after[net] - before[net + "_target"])
        torch.testing.assert_close(after[net + "_target"], expected, rtol=1e-6, atol=1e-7)
        assert not torch.equal(before[net + "_target"], after[net + "_target"])


def test_the_critic_loss_is_the_sum_of_both_mse_to_the_same_target():
    agent = tiny_agent(discount=0.0)
    set_constant(agent.critic, [1.0, -2.0])
    rows = torch.zeros(8, 2 * 2 + 1 + 2)
    rows[:, 3] = 4.0  # r
    stats = agent.update(td3_ant.ReplayBuffer(2, 1, 8).split(rows))
    critic_loss, q_mean = stats["critic_loss"], stats["q_mean"]
    assert critic_loss.item() == pytest.approx((4 - 1) ** 2 + (4 + 2) ** 2)
    assert q_mean.item() == pytest.approx(1.0)  # mean Q1(s, a), before the step


def test_buffer_wraps_at_capacity_and_samples_only_filled_rows():
    buf = td3_ant.ReplayBuffer(1, 1, 5)
    for k in range(3):
        buf.add([k], [0.5], float(k), 1.0, [k + 1])
    assert buf.size == 3
    s, a, r, nd, s2 = buf.sample(2000)
    assert set(s[:, 0].tolist()) == {0.0, 1.0, 2.0}  # all filled rows, nothing else
    torch.testing.assert_close(s2, s + 1)
    assert bool((a == 0.5).all()) and bool((nd == 1).all()) and torch.equal(r, s)
    for k in range(3, 7):
        buf.add([k], [0.5], float(k), 0.0 if k == 6 else 1.0, [k + 1])
    assert (buf.count, buf.size) == (7, 5)
    assert buf.rows[:, 0].tolist() == [5.0, 6.0, 2.0, 3.0, 4.0]  # transitions 5 and 6 replaced 0 and 1
    assert set(buf.sample(2000).s[:, 0].tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}
