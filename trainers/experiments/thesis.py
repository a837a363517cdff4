"""The thesis's experiments (Table 4.2) and the options of a reproduction.

``EXPERIMENTS`` maps an experiment id to its map, vision and the thesis's published figures
(Tables 5.1 and 5.2; docs/RULES.md, "Published results").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from ..config import ConfigError, TrainConfig


class Experiment(NamedTuple):
    """One row of the thesis's Table 4.2 with its published result."""

    id: int
    map: str
    vision: int
    thesis_return: float | None
    """Mean final return over the thesis's 10 simulations; None where it did not converge."""
    thesis_stderr: float | None
    thesis_seconds: int | None
    """Average wall time of one thesis simulation (hardware unknown, Keras)."""
    note: str


EXPERIMENTS: dict[int, Experiment] = {
    e.id: e
    for e in (
        Experiment(1, "simple_1", 3, 165.4, 19.2, 388, ""),
        Experiment(2, "simple_1", 0, 156.1, 37.9, 492, ""),
        Experiment(3, "simple_3", 3, 546.8, 17.4, 538, ""),
        Experiment(4, "simple_3", 0, None, None, None, "did not converge"),
        Experiment(5, "complex_2", 3, 346.2, 6.9, 751, ""),
        Experiment(6, "complex_2", 0, 153.5, 12.0, 849, "only one piece"),
        Experiment(7, "complex_4", 3, 707.0, 19.5, 917, ""),
        Experiment(8, "complex_4", 0, None, None, None, "did not converge"),
    )
}

#: Agent fields that decide a reproduction's numbers; a resumed run must not change them.
AGENT_FIELDS = (
    "hidden",
    "lr",
    "gamma",
    "buffer_size",
    "batch_size",
    "updates_per_step",
    "frames_per_batch",
    "eps_init",
    "eps_decay",
    "eps_min",
    "target",
    "target_interval",
    "tau",
    "double",
    "truncation_as_terminal",
    "max_steps",
    "pieces_array",
    "position",
)
#: Config fields a reproduction decides itself: a ``--config`` file naming one is refused.
DECIDED_FIELDS = {
    "map": "each experiment has its map",
    "vision": "each experiment has its vision",
    "seed": "the seeds are 0..--seeds - 1",
    "n_robots": "the thesis maps have one robot",
    "episodes": "use --episodes",
    "agent": "the reproduction trains the DQN agent",
    "engine": "the reproduction runs the batched engine",
    "out": "use --out",
    "checkpoint_every": "use --checkpoint-every",
    "tensorboard": "use --tensorboard",
    "quiet": "not used by the reproduction",
    "tabular_lr": "the reproduction trains the DQN agent",
}


def agent_config(values: dict, source: str) -> TrainConfig:
    """The agent settings of a ``--config`` file; fields the reproduction decides itself are
    refused with one line naming the file and the field."""
    for name in values:
        if name in DECIDED_FIELDS:
            raise ConfigError(
                f"{source}: {name} cannot be set for a reproduction ({DECIDED_FIELDS[name]})"
            )
    return TrainConfig(**values)


@dataclass
class ReproduceOptions:
    """What ``warehouse reproduce`` runs."""

    experiments: list[int] = field(default_factory=lambda: list(EXPERIMENTS))
    """Experiment ids (Table 4.2)."""
    seeds: int = 10
    """Simulations per experiment, seeds 0..seeds - 1."""
    episodes: int = 500
    """Episodes per simulation."""
    out: Path = Path("reproduction")
    """Output folder."""
    agent: TrainConfig = field(default_factory=TrainConfig)
    """Agent settings (only ``AGENT_FIELDS`` are used)."""
    jobs: int = 2
    """Processes, one batch of simulations each."""
    checkpoint_every: int = 100
    """Episodes (of a batch's slowest simulation) between checkpoints of a running batch."""
    batch_size: int | None = None
    """Simulations per batch; None splits the pending simulations into ``jobs`` batches."""
    tensorboard: bool = False
    """Log each simulation's scalars to ``out/tensorboard/exp<E>-seed<S>``."""

    def validate(self) -> ReproduceOptions:
        unknown = [e for e in self.experiments if e not in EXPERIMENTS]
        if unknown or not self.experiments:
            raise ConfigError(f"experiments must be ids from 1 to 8, got {self.experiments}")
        for name in ("seeds", "episodes", "jobs", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        if self.batch_size is not None and (
            isinstance(self.batch_size, bool)
            or not isinstance(self.batch_size, int)
            or self.batch_size < 1
        ):
            raise ConfigError(f"batch_size must be an integer >= 1, got {self.batch_size!r}")
        self.agent = self.agent.replace(
            episodes=self.episodes, checkpoint_every=self.checkpoint_every, engine="batched"
        ).validate()
        if self.agent.agent != "dqn":
            raise ConfigError("the reproduction trains the DQN agent; agent must be dqn")
        if self.tensorboard:
            import importlib.util

            if importlib.util.find_spec("tensorboard") is None:
                raise ConfigError(
                    "--tensorboard needs the tensorboard package: pip install tensorboard"
                )
        return self

    def settings(self) -> dict:
        """What decides the numbers (a resumed reproduction must keep it)."""
        return {
            "episodes": self.episodes,
            "agent": {k: getattr(self.agent, k) for k in AGENT_FIELDS},
        }


__all__ = [
    "AGENT_FIELDS",
    "EXPERIMENTS",
    "Experiment",
    "ReproduceOptions",
    "agent_config",
]
