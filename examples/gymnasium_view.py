"""The single-robot Gymnasium view, as Stable-Baselines3 or CleanRL code would use it.

python examples/gymnasium_view.py
"""

import gymnasium

import warehouse


def main() -> None:
    env = gymnasium.make(warehouse.ENV_ID, map="complex_4", vision=3)
    obs, info = env.reset(seed=0)
    total = 0.0
    plan = warehouse.solve("complex_4")
    for action in plan.actions:  # the exact solver's plan, replayed
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
    print(
        f"{env.spec.id}: obs {obs.shape}, replayed optimal return {total:g}, "
        f"terminated={terminated}"
    )


if __name__ == "__main__":
    main()
