"""A short workload of td3_ant.py's products, run by test_vendors.py natively and under an emulated CPU
(`qemu-x86_64 -cpu Haswell python tests/vendor_workload.py [UPDATES]`): the Ant's sizes and Table 1's
networks, random transitions, UPDATES updates (default 2: a critic step, then a critic and an actor step),
act() and an evaluation of EPISODES episodes, each cut at EVALUATION_STEPS. It prints a hash of every network and optimizer
state, the action and the evaluation's return: one differing bit changes a line. The numerics' variables
must be set before it starts (td3_ant.numerics_env): it starts no other process, so none leaves qemu."""

import hashlib
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import td3_ant  # noqa: E402  (reads the numerics from the environment before numpy and torch load)

np, torch = td3_ant.np, td3_ant.torch
EVALUATION_STEPS, EPISODES = 50, 3  # the evaluation: 3 episodes, each cut at 50 steps


def digest(t) -> str:
    data = t.detach().contiguous().numpy().tobytes() if isinstance(t, torch.Tensor) else repr(t).encode()
    return hashlib.sha256(data).hexdigest()[:16]


def main(updates: int) -> None:
    td3_ant.configure_torch(1)
    cfg = td3_ant.Config()
    obs_dim, act_dim, low, high = td3_ant.env_dims(cfg.env)
    torch.manual_seed(cfg.seed)
    agent = td3_ant.TD3(obs_dim, act_dim, low, high, cfg)
    buffer = td3_ant.ReplayBuffer(obs_dim, act_dim, 1000)
    rng = np.random.default_rng(cfg.seed)
    env, obs = td3_ant.fresh_env(cfg.env, cfg.seed)
    for _ in range(cfg.batch_size):  # environment transitions, as the random steps store them
        action = rng.uniform(low, high).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        buffer.add(obs, action, reward, 0.0 if terminated else 1.0, next_obs)
        obs = next_obs if not (terminated or truncated) else env.reset()[0]
    env.close()
    print(f"numerics {td3_ant.NUMERICS_LOADED}, vendor-neutral products: {td3_ant.PORTABLE_LOADED}")
    spec = td3_ant.gym.spec(cfg.env)  # the same env, its episodes cut at EVALUATION_STEPS
    td3_ant.gym.register("ShortAnt-v0", spec.entry_point, max_episode_steps=EVALUATION_STEPS)
    evaluation = lambda: td3_ant.evaluate_policy(agent.actor.params, "ShortAnt-v0", cfg.seed, EPISODES)
    print(f"evaluation before the updates: {evaluation()!r}")  # as a run's step-0 evaluation
    for k in range(updates):
        losses = agent.update(buffer.sample(cfg.batch_size))
        print(
            f"update {k + 1}: "
            + " ".join(digest(losses[name]) for name in td3_ant.STATISTICS if name in losses)
        )
    for name in ("actor", "critic", "actor_target", "critic_target"):
        print(f"{name}: {digest(getattr(agent, name).flat)}")
    for name in ("actor_optimizer", "critic_optimizer"):
        state = getattr(agent, name).state_dict()["state"]
        print(f"{name}: " + " ".join(digest(state[0][k]) for k in ("exp_avg", "exp_avg_sq") if state))
    print(f"act: {digest(torch.from_numpy(agent.act(obs)))}")
    print(f"evaluation after them: {evaluation()!r}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
