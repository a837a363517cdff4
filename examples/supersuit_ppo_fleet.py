"""SuperSuit + Stable-Baselines3 PPO: one policy shared by a fleet of two robots (fleet_3).

python examples/supersuit_ppo_fleet.py [--steps 100000] [--seed 0]

Needs ``pip install -e '.[examples]'`` (stable-baselines3, supersuit).
``pettingzoo_env_to_vec_env_v1`` turns the fleet into a vector env with one entry per robot
(parameter sharing: both robots feed and use the same PPO policy; each sees its own position,
so they can still act differently), and ``concat_vec_envs_v1`` stacks 4 copies of it into an
SB3 ``VecEnv`` of 8. The env runs with ``finished="stay"``: a robot that reaches the goal stays
in ``agents`` (off the grid, actions ignored, reward 0) until the episode ends, which SuperSuit
needs, since its black-death wrapper is broken in 3.11 (episodes never end).

Measured here (2-core CPU, SB3 2.9.2, SuperSuit 3.11, ``OMP_NUM_THREADS=1``, 2-3 minutes a
run): with the defaults (100 000 robot steps, rollouts of 256) the greedy team return is 776 on
seed 0, the team optimum (``warehouse.solve``), and 578 (three pieces
delivered) on seeds 1 and 2; 200 000 steps gave 578 again on seed 1. SB3's rollouts of 2048
did worse: 578 and a failure (no robot at the goal) on seeds 0 and 1 with 200 000 steps, and
a failure on seeds 0 to 2 with a step limit of 100. The last line reads
``greedy team return R (robot_0 a, robot_1 b), team optimum 776``.
"""

import argparse

import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

import warehouse

SETTINGS = dict(map="fleet_3", n_robots=2, finished="stay")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="robot steps (100000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    parser.add_argument(
        "--n-steps", type=int, default=256, help="steps per robot and rollout (256)"
    )
    parser.add_argument("--max-steps", type=int, default=500, help="episode step limit (500)")
    args = parser.parse_args()
    settings = dict(SETTINGS, max_steps=args.max_steps)

    env = ss.pettingzoo_env_to_vec_env_v1(warehouse.parallel_env(**settings))
    env = ss.concat_vec_envs_v1(env, 4, num_cpus=0, base_class="stable_baselines3")
    # ConcatVecEnv has no seed(), so PPO(seed=...) would fail; seed torch and numpy here
    # instead (the world itself has no randomness).
    set_random_seed(args.seed)
    # SB3's defaults but for shorter rollouts: 8 x 256 = 2048 steps per update (SB3's 2048
    # per env would be 16 384) give more updates for the budget.
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, verbose=0)
    model.learn(total_timesteps=args.steps)

    # One greedy episode, both robots driven by the shared policy.
    world = warehouse.parallel_env(**settings)
    obs, _ = world.reset(seed=args.seed)
    while world.agents:
        obs = world.step(
            {a: int(model.predict(obs[a], deterministic=True)[0]) for a in world.agents}
        )[0]
    returns = world.episode_returns
    detail = ", ".join(f"{a} {r:g}" for a, r in returns.items())
    optimum = warehouse.solve(world.layout).total_return  # the best joint plan
    print(f"greedy team return {sum(returns.values()):g} ({detail}), team optimum {optimum:g}")


if __name__ == "__main__":
    main()
