"""A Config is valid as made: Table 1's TD3 by default, the DDPG preset by name, explicit values first, and a
value out of range refused at construction with the command line's own message."""

import dataclasses

import pytest

import td3_ant
from conftest import run_cli


def test_the_default_config_is_table_1s_td3_and_ddpg_is_its_preset():
    cfg = td3_ant.Config()
    assert (cfg.twin, cfg.policy_noise, cfg.policy_freq) == (True, 0.2, 2)
    assert (cfg.hidden, cfg.lr, cfg.batch_size, cfg.buffer_size) == ((400, 300), 1e-3, 100, 1_000_000)
    ddpg = td3_ant.Config(policy="DDPG")
    assert (ddpg.twin, ddpg.policy_noise, ddpg.policy_freq) == (False, 0.0, 1)
    mixed = td3_ant.Config(policy="DDPG", twin=True, policy_freq=3)  # explicit values win over the preset
    assert (mixed.twin, mixed.policy_noise, mixed.policy_freq) == (True, 0.0, 3)
    assert dataclasses.replace(cfg, max_timesteps=10**6).policy_noise == 0.2


@pytest.mark.parametrize("change, message", [
    (dict(tau=2.0), "--tau must be in (0, 1], got 2.0"),
    (dict(batch_size=0), "--batch_size must be positive, got 0"),
    (dict(start_timesteps=10, max_timesteps=5), "--start_timesteps (10) exceeds --max_timesteps (5)"),
    (dict(seed=2**31), "--seed must be 0 to 2**31 - 1, got 2147483648"),
    (dict(hidden=(0, 3)), "--hidden must be 1..100000, got (0, 3)"),
    (dict(policy="SAC"), "--policy must be one of TD3, DDPG, got 'SAC'"),
])  # fmt: skip
def test_a_value_out_of_range_raises_at_construction_with_the_command_lines_message(change, message):
    with pytest.raises(td3_ant.UsageError) as raised:
        td3_ant.Config(**change)
    assert str(raised.value) == message
    cfg = td3_ant.Config()
    with pytest.raises(td3_ant.UsageError):
        dataclasses.replace(cfg, **change)  # replace() checks too


def test_the_command_line_says_the_same_line_and_exits_2(tmp_path):
    out = tmp_path / "run"
    r = run_cli("--tau", "2", "--out", out)
    assert r.returncode == 2 and r.stderr == "td3_ant.py: error: --tau must be in (0, 1], got 2.0\n"
    assert not out.exists()
