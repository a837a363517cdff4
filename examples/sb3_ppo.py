"""Stable-Baselines3 PPO, SB3's defaults, on four copies of the Gymnasium view (simple_1).

python examples/sb3_ppo.py [--steps 50000] [--seed 0]

Needs ``pip install -e '.[examples]'`` (stable-baselines3). ``make_vec_env`` builds the
four envs from the registered id (``import warehouse`` registers it) and wraps each in a
``Monitor``; PPO's defaults (2048 steps per env and rollout, 10 epochs of minibatches of 64)
work unchanged (``--n-steps`` only shrinks the rollout for the tests). PPO trains in whole
rollouts, so any budget runs at least one rollout of 4 x ``--n-steps`` env steps. Measured here
(2-core CPU, SB3 2.9.2, ``OMP_NUM_THREADS=1``): with the default 50 000 steps the greedy return
is the optimum 188 on seeds 0, 1 and 2 (seed 0 already after its first rollout of 8192 steps).
The last line reads ``greedy return R, optimum 188``.
"""

import argparse

import gymnasium
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import warehouse

MAP = "simple_1"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="env steps to train (50000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    parser.add_argument(
        "--n-steps", type=int, default=2048, help="steps per env and rollout (2048, SB3's)"
    )
    args = parser.parse_args()

    vec_env = make_vec_env(warehouse.ENV_ID, n_envs=4, seed=args.seed, env_kwargs={"map": MAP})
    model = PPO("MlpPolicy", vec_env, n_steps=args.n_steps, seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.steps)

    # One greedy episode on a fresh env (the world has no randomness).
    env = gymnasium.make(warehouse.ENV_ID, map=MAP)
    obs, _ = env.reset(seed=args.seed)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(int(action))
        total += reward
        done = terminated or truncated
    optimum = warehouse.solve(MAP).total_return
    print(f"greedy return {total:g}, optimum {optimum:g}")


if __name__ == "__main__":
    main()
