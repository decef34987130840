"""gymnasium's two endings: a termination cuts the bootstrap (not_done = 0), a time limit does not."""

import numpy as np

import td3_ant


def stored_transitions(env_id, out, steps=20):
    cfg = td3_ant.Config(
        env=env_id,
        max_timesteps=steps,
        start_timesteps=steps,
        eval_freq=steps,
        eval_episodes=1,
        batch_size=4,
        save_model=False,
        out=out,
        hidden=(4, 3),
    )
    run = td3_ant.Run(cfg)
    assert td3_ant.run_training(run) == 0
    s, _, _, nd, s2 = run.buffer.split(run.buffer.rows[:steps])
    return s[:, 0].numpy(), s2[:, 0].numpy(), nd[:, 0].numpy(), run.episode_num


def test_termination_is_stored_with_not_done_zero(tmp_path):
    s, s2, nd, episodes = stored_transitions("Terminating-v0", str(tmp_path))
    assert episodes == 4  # ends at steps 5, 10, 15, 20
    np.testing.assert_array_equal(nd, (s2 != 5).astype(np.float32))
    np.testing.assert_array_equal(s, np.tile(np.arange(5), 4))  # and the next episode starts from reset


def test_time_limit_truncation_is_stored_with_not_done_one(tmp_path):
    s, s2, nd, episodes = stored_transitions("Truncating-v0", str(tmp_path))
    assert episodes == 2  # truncated at steps 7 and 14
    assert nd.tolist() == [1.0] * 20
    np.testing.assert_array_equal(s[:15], np.r_[np.arange(7), np.arange(7), 0])  # reset on truncation too
