"""Stable-Baselines3 PPO on ``warehouse.vector_env``: N worlds in one numpy step, as an SB3 VecEnv.

python examples/sb3_vector.py [--steps 50000] [--envs 8] [--seed 0]

Needs ``pip install -e '.[examples]'`` (stable-baselines3). SB3 takes its own ``VecEnv``
class, not a Gymnasium ``VectorEnv``; :class:`WarehouseVecEnv` (below, about 60 lines) is
the adapter: it runs the vector env with ``autoreset_mode="same_step"``, which is SB3's
convention (a world that ends is reset in the same step, its last observation in
``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]`` at the step limit),
and ``VecMonitor`` adds the episode returns SB3 logs. PPO's defaults work unchanged
(``--n-steps`` only shrinks the rollout for the tests). Measured here (2-core CPU, SB3 2.9.2,
``OMP_NUM_THREADS=1``): with the defaults (50 000 steps, 8 worlds on ``simple_1``) the greedy
return is the optimum 188 on seed 0. The last line reads ``greedy return R, optimum 188``.
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import warehouse

MAP = "simple_1"


class WarehouseVecEnv(VecEnv):
    """``warehouse.vector_env(num_envs, **kwargs)`` (one robot) as Stable-Baselines3's
    ``VecEnv``: observations ``(N, D)`` float32, rewards ``(N,)``, ``dones`` ``(N,)`` bool
    (terminated or truncated), ``infos`` one dict per world."""

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        self.vector = warehouse.vector_env(num_envs, autoreset_mode="same_step", **kwargs)
        if self.vector.n_robots != 1:
            raise ValueError("WarehouseVecEnv serves one robot per world; use SuperSuit for fleets")
        space = self.vector.single_observation_space
        super().__init__(num_envs, space, self.vector.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, _ = self.vector.reset(seed=seed)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.vector.step(self._actions)
        dones = terminated | truncated
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):  # SAME_STEP: obs[i] is already the next episode's
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.vector.close()

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self.vector, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.vector, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        return [getattr(self.vector, method_name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="env steps to train (50000)")
    parser.add_argument("--envs", type=int, default=8, help="worlds stepped together (8)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    parser.add_argument(
        "--n-steps", type=int, default=2048, help="steps per world and rollout (2048, SB3's)"
    )
    args = parser.parse_args()

    vec_env = VecMonitor(WarehouseVecEnv(args.envs, map=MAP))
    vec_env.seed(args.seed)
    model = PPO("MlpPolicy", vec_env, n_steps=args.n_steps, seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.steps)

    # One greedy episode on a fresh single env (the world has no randomness).
    env = gymnasium.make(warehouse.ENV_ID, map=MAP)
    obs, _ = env.reset(seed=args.seed)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(int(action))
        total += reward
        done = terminated or truncated
    print(f"greedy return {total:g}, optimum {warehouse.solve(MAP).total_return:g}")


if __name__ == "__main__":
    main()
