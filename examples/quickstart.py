"""Quick start: one robot, a random policy, and the exact optimum for comparison.

python examples/quickstart.py
"""

import numpy as np

import warehouse


def main() -> None:
    env = warehouse.parallel_env(map="simple_3", vision=3, max_steps=500)
    observations, infos = env.reset(seed=0)
    print("observation width:", env.observation_space("robot_0").shape[0])  # 32
    rng = np.random.default_rng(0)
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(
            {agent: int(rng.integers(4)) for agent in env.agents}
        )
    plan = warehouse.solve("simple_3")
    print(f"random return {env.episode_returns['robot_0']:g}, optimum {plan.total_return:g}")


if __name__ == "__main__":
    main()
