"""Stable-Baselines3 DQN on the single-robot Gymnasium view (simple_1, optimum 188).

python examples/sb3_dqn.py [--steps 50000] [--seed 0]

Needs ``pip install -e '.[examples]'`` (stable-baselines3). SB3's DQN defaults do not
reach the optimum here (seed 0, 50 000 steps: greedy return -500); these settings do (SB3's
defaults in brackets): learning rate 1e-3 (1e-4), the target network refreshed every 500 steps
(10 000), exploration annealed over 30 % of the run (10 %) and learning from step 1000 (100).
Measured here (2-core CPU, SB3 2.9.2, torch 2.13, ``OMP_NUM_THREADS=1``): with the default
50 000 steps the greedy return is the optimum 188 on seeds 0, 1 and 2, in 40-70 s each. The
last line reads ``greedy return R, optimum 188``.
"""

import argparse

import gymnasium
from stable_baselines3 import DQN

import warehouse

MAP = "simple_1"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="env steps to train (50000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    args = parser.parse_args()

    env = gymnasium.make(warehouse.ENV_ID, map=MAP)  # obs (30,), Discrete(4), 500-step limit
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        target_update_interval=500,
        exploration_fraction=0.3,
        learning_starts=1000,
        seed=args.seed,
        verbose=0,
    )
    model.learn(total_timesteps=args.steps)

    # One greedy episode: the world has no randomness, so one episode is the policy's return.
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
