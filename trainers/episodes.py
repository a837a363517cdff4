"""Episode bookkeeping over collected batches: one metrics row per finished episode."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase

from .exploration import EPSILON_KEY, GROUP


@dataclass
class EpisodeTracker:
    """Accumulates steps of the running episode across batches of ``[T]`` env steps."""

    n_robots: int
    episodes: int = 0
    env_steps: int = 0
    _return: float = 0.0
    _steps: int = 0
    _loss_sum: float = 0.0
    _loss_count: int = 0
    _pieces: list[int] = field(default_factory=list)
    _reached: list[bool] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._reset_episode()

    def _reset_episode(self) -> None:
        self._return, self._steps = 0.0, 0
        self._loss_sum, self._loss_count = 0.0, 0
        self._pieces = [0] * self.n_robots
        self._reached = [False] * self.n_robots

    def state(self) -> dict:
        """Plain data for a checkpoint."""
        return dict(self.__dict__)

    @classmethod
    def from_state(cls, state: dict) -> EpisodeTracker:
        tracker = cls(state["n_robots"])
        tracker.__dict__.update(state)
        return tracker

    def add_losses(self, losses: list[float]) -> None:
        self._loss_sum += sum(losses)
        self._loss_count += len(losses)

    def consume(self, batch: TensorDictBase) -> list[dict]:
        """Feed a batch ``[T]``; returns a row for each episode that ended in it."""
        nxt = batch.get("next")
        rewards = nxt.get((GROUP, "reward")).reshape(len(batch), -1).sum(-1).tolist()
        done = nxt.get("done").reshape(-1).tolist()
        robot_done = nxt.get((GROUP, "done")).reshape(len(batch), -1)
        robot_term = nxt.get((GROUP, "terminated")).reshape(len(batch), -1)
        carrying = nxt.get((GROUP, "info", "carrying")).reshape(len(batch), -1)
        if (GROUP, "mask") in batch.keys(include_nested=True):
            alive = batch.get((GROUP, "mask")).reshape(len(batch), -1)
        else:
            alive = torch.ones_like(robot_done)
        finishing = (robot_done & alive).tolist()
        robot_term, carrying = robot_term.tolist(), carrying.tolist()
        epsilon = batch.get(EPSILON_KEY).reshape(-1).tolist()
        rows = []
        for t in range(len(batch)):
            self._return += rewards[t]
            self._steps += 1
            self.env_steps += 1
            for i in range(self.n_robots):
                if finishing[t][i]:
                    self._pieces[i] = int(carrying[t][i])
                    self._reached[i] = bool(robot_term[t][i])
            if done[t]:
                self.episodes += 1
                rows.append(
                    {
                        "episode": self.episodes,
                        "return": self._return,
                        "steps": self._steps,
                        "pieces": sum(self._pieces),
                        "reached_goal": all(self._reached),
                        "epsilon": epsilon[t],
                        "mean_loss": (self._loss_sum / self._loss_count)
                        if self._loss_count
                        else float("nan"),
                        "env_steps": self.env_steps,
                    }
                )
                self._reset_episode()
        return rows
