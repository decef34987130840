"""Under the portable numerics every matrix product of the networks goes through `linear`: none has fewer
than PAD rows or outputs, where MKL's kernels differ between Intel and AMD CPUs. Recorded from aten's own
calls (a TorchDispatchMode), forward and backward, in act, update and an evaluation."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.utils._python_dispatch import TorchDispatchMode

import td3_ant

ANT = dict(obs_dim=28, act_dim=8)  # AntBulletEnv-v0's sizes
PENDULUM = dict(obs_dim=3, act_dim=1)  # Pendulum-v1's: inputs narrower than PAD


class Products(TorchDispatchMode):
    """Records (op, rows, outputs) of each fp32 matrix product aten computes while active."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.overloadpacket.__name__
        if name in ("mm", "bmm", "addmm", "baddbmm", "mv", "addmv", "dot", "vdot", "_addmm_activation"):
            a, b = (args[1], args[2]) if name.startswith(("add", "badd", "_addmm")) else args[:2]
            if a.dtype == torch.float32:
                rows = a.shape[-2] if a.dim() >= 2 else 1
                outputs = b.shape[-1] if b.dim() >= 2 else 1
                self.seen.append((name, rows, outputs))
        return func(*args, **(kwargs or {}))

    def skinny(self) -> list:
        return [p for p in self.seen if min(p[1], p[2]) < td3_ant.PAD]


def agent(cfg=None, dims=ANT):
    cfg = cfg or td3_ant.Config()
    low, high = -np.ones(dims["act_dim"], np.float32), np.ones(dims["act_dim"], np.float32)
    return td3_ant.TD3(dims["obs_dim"], dims["act_dim"], low, high, cfg)


def batch(cfg, dims=ANT):
    buffer = td3_ant.ReplayBuffer(dims["obs_dim"], dims["act_dim"], cfg.batch_size)
    return buffer.split(torch.randn(cfg.batch_size, buffer.width))


def test_portable_numerics_are_loaded_here():
    assert td3_ant.PORTABLE_LOADED  # conftest set them before torch loaded


def test_the_recorder_sees_a_skinny_product_that_bypasses_linear():
    x, w, b = torch.randn(1, 28), torch.randn(400, 28), torch.randn(400)
    with Products() as products:
        F.linear(x, w, b)
    assert products.skinny() == [("addmm", 1, 400)]
    with Products() as products:
        td3_ant.linear({"l.weight": w, "l.bias": b}, "l", x)
    assert products.seen == []  # one row: a broadcast multiply and a sum, no product


@pytest.mark.parametrize(
    "dims, hidden, batch_size", [(ANT, (400, 300), 100), (ANT, (64, 32), 7), (PENDULUM, (8, 8), 32)]
)
def test_every_product_of_an_update_has_pad_rows_and_outputs(dims, hidden, batch_size):
    cfg = td3_ant.Config(hidden=hidden, batch_size=batch_size, policy_freq=1)  # an actor step too
    td3 = agent(cfg, dims)
    with Products() as products:
        stats = td3.update(batch(cfg, dims))
    assert "actor_loss" in stats
    assert len(products.seen) >= 20 and products.skinny() == []  # forward and backward, every layer


def test_every_product_of_act_and_of_an_evaluation_has_pad_rows_and_outputs():
    td3 = agent()
    with Products() as products:
        td3.act(np.zeros(ANT["obs_dim"], np.float32))
    assert products.skinny() == []
    pendulum = td3_ant.TD3(3, 1, np.array([-2.0]), np.array([2.0]), td3_ant.Config())
    with Products() as products:
        td3_ant.evaluate_policy(pendulum.actor.params, "Pendulum-v1", 0, episodes=1)
    assert products.skinny() == []
