"""The envs' facts behind `Run.new_episode`: a reused env after reset(seed) is not a fresh one after
reset(seed) (the Ant's first observation differs), so a run rebuilds its env after each checkpoint, where a
resume starts; a fresh env reset twice is the reused one, for the Bullet suite and Pendulum."""

import numpy as np
import pytest

import td3_ant

ENVS = [
    "AntBulletEnv-v0",
    "HopperBulletEnv-v0",
    "HalfCheetahBulletEnv-v0",
    "Walker2DBulletEnv-v0",
    "Pendulum-v1",
]


def steps(env, actions):
    return [env.step(a)[:4] for a in actions]


@pytest.mark.parametrize("env_id", ENVS)
def test_a_fresh_env_reset_twice_is_the_reused_env(env_id):
    rng = np.random.default_rng(0)
    used, _ = td3_ant.fresh_env(env_id, 1)
    actions = [
        rng.uniform(used.action_space.low, used.action_space.high).astype(np.float32) for _ in range(300)
    ]
    for _, _, terminated, truncated in steps(used, actions[:150]):  # an episode, or a part of one
        if terminated or truncated:
            used.reset(seed=5)
    again, first = used.reset(seed=7)[0], td3_ant.fresh_env(env_id, 7)
    twice, _ = td3_ant.fresh_env(env_id, 123)
    assert np.array_equal(twice.reset(seed=7)[0], again)
    for (o1, r1, t1, u1), (o2, r2, t2, u2) in zip(steps(used, actions[150:]), steps(twice, actions[150:])):
        assert np.array_equal(o1, o2) and (r1, t1, u1) == (r2, t2, u2)
    if env_id == "AntBulletEnv-v0":  # why twice: the first reset of a fresh Ant is another observation
        assert not np.array_equal(first[1], again)
    for env in (used, twice, first[0]):
        env.close()
