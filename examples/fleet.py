"""Three robots share four pieces on the fleet map; prints the grid as they move.

python examples/fleet.py [--steps N]
"""

import argparse

import numpy as np

import warehouse


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10, help="steps to show (10)")
    args = parser.parse_args()
    env = warehouse.parallel_env(map="fleet_3", render_mode="ansi", max_steps=args.steps)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    print(env.render())
    while env.agents:
        _, rewards, _, _, infos = env.step({a: int(rng.integers(4)) for a in env.agents})
        print(env.render())
    print("returns:", env.episode_returns)


if __name__ == "__main__":
    main()
