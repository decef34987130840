"""--precision bf16: the same update as fp32 within bfloat16's rounding; fp32 stays the default."""

import numpy as np
import torch

import td3_ant


def agent(precision):
    torch.manual_seed(0)
    cfg = td3_ant.Config(twin=True, policy_noise=0.2, policy_freq=2, precision=precision)
    return td3_ant.TD3(28, 8, -np.ones(8), np.ones(8), cfg, torch.device("cpu"))


def test_bf16_updates_stay_close_to_fp32_from_the_same_weights_and_batches():
    fp32, bf16 = agent("fp32"), agent("bf16")
    start = fp32.critic.flat.clone()
    assert torch.equal(start, bf16.critic.flat)  # the same initial weights
    gen = torch.Generator().manual_seed(1)
    for u in range(6):
        s, a, s2 = (
            torch.randn(100, 28, generator=gen),
            torch.rand(100, 8, generator=gen) * 2 - 1,
            torch.randn(100, 28, generator=gen),
        )
        r, nd = torch.randn(100, 1, generator=gen), torch.ones(100, 1)
        losses = []
        for ag in (fp32, bf16):
            torch.manual_seed(10 + u)  # the same target-policy noise
            losses.append(ag.update(torch.cat((s, a), 1), s, a, r, nd, s2)[0].item())
        # bfloat16 keeps 8 bits of mantissa (relative rounding 2^-8 = 0.4% per product): the loss agrees to 5%
        assert abs(losses[1] - losses[0]) <= 0.05 * abs(losses[0]), losses
    for name in ("actor", "critic"):
        moved32 = getattr(fp32, name).flat - (start if name == "critic" else agent("fp32").actor.flat)
        moved16 = getattr(bf16, name).flat - (start if name == "critic" else agent("fp32").actor.flat)
        # Adam's steps of lr = 1e-3 each: the same direction and size, within bfloat16's rounding of the gradients
        cos = torch.nn.functional.cosine_similarity(moved32, moved16, dim=0).item()
        assert cos > 0.9 and bool(moved16.abs().max() > 0), (name, cos)
    assert not torch.equal(fp32.critic.flat, bf16.critic.flat)  # bf16 really computed in bfloat16


def test_only_the_middle_layers_compute_in_bfloat16():
    p = td3_ant.in_precision(agent("bf16").critic.p, torch.bfloat16)
    middle = {k for k in p if k.startswith(("l2.", "l5."))}
    assert middle == {"l2.weight", "l2.bias", "l5.weight", "l5.bias"}
    assert {k for k, v in p.items() if v.dtype == torch.bfloat16} == middle  # first and last layers: fp32
    assert td3_ant.in_precision(agent("fp32").critic.p, torch.float32) is not None
    assert td3_ant.Config().precision == "fp32"
