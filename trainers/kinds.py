"""The one registry of agent kinds: what ``train``, ``--resume``, ``evaluate`` and
:func:`load_agent` dispatch on.

A kind names an engine module (with ``train(config, run, world, logger, resume) -> summary``)
and how its checkpoints become a greedy actor. The kind is written into every checkpoint as
``"agent"``. Engines are imported only when used, so the command line starts without torch.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import ConfigError, TrainConfig


@dataclass(frozen=True)
class AgentKind:
    name: str
    module: str
    """The engine module: ``train(config, run, world, logger, resume) -> summary``."""
    description: str

    def engine(self):
        return importlib.import_module(self.module)


#: The engine kinds, by the name a checkpoint's ``"kind"`` holds: which engine wrote it (the
#: learner, dqn / vdn / qmix / tabular, is its ``"agent"``, as in the config).
AGENT_KINDS: dict[str, AgentKind] = {
    kind.name: kind
    for kind in (
        AgentKind("pettingzoo", "trainers.engines.pettingzoo", "Q-network, PettingZoo env"),
        AgentKind("batched", "trainers.engines.batched", "Q-networks of S batched simulations"),
        AgentKind("tabular", "trainers.engines.tabular", "Q-table baseline"),
        AgentKind("many-maps", "trainers.engines.many_maps", "one Q-network, many worlds"),
        AgentKind("ppo", "trainers.engines.ppo", "IPPO / MAPPO, PettingZoo env"),
        AgentKind("supervised", "trainers.engines.supervised", "Q-network on exact Q*, layouts"),
    )
}


def kind_of(config: TrainConfig) -> AgentKind:
    """The engine kind a config trains."""
    if config.agent == "tabular":
        return AGENT_KINDS["tabular"]
    if config.agent in ("ippo", "mappo"):
        return AGENT_KINDS["ppo"]
    if config.agent == "supervised":
        return AGENT_KINDS["supervised"]
    if config.layouts is not None or config.envs > 1:  # one learner over E worlds
        return AGENT_KINDS["many-maps"]
    return AGENT_KINDS["batched" if config.engine == "batched" else "pettingzoo"]


@dataclass(frozen=True)
class LoadedAgent:
    """A trained agent: its kind, the config it was trained with, and its greedy actor
    (:meth:`act`)."""

    kind: str
    config: TrainConfig
    actor: Callable[[Any, Any], Any]
    """``actor(world, observations [k, D] float32) -> actions [k]`` for the k robots on the
    grid (``world.agents``), in that order."""
    path: Path
    layout: Any = None
    """The run's kept copy of its map, when it has one (``map.txt``)."""
    network: Any = None
    """The greedy Q-network (``torch.nn.Module``, observations ``[k, D]`` -> values
    ``[k, A]``) of a network agent; None for the Q-table."""

    def act(self, world, observations):
        """The greedy actions of the robots on ``world``'s grid. ``observations``: what the
        env's ``reset()`` / ``step()`` returned, a dict ``{robot: (D,) float32}``, giving a
        dict ``{robot: int}`` to pass to ``step()``; or an array ``[k, D]`` for the k robots
        of ``world.agents`` in order, giving an int64 array ``[k]``."""
        if isinstance(observations, dict):
            import numpy as np

            robots = [a for a in world.agents if a in observations]
            if not robots:
                return {}
            stacked = np.stack([np.asarray(observations[a], dtype=np.float32) for a in robots])
            actions = self.actor(world, stacked)
            return {a: int(x) for a, x in zip(robots, actions)}
        return self.actor(world, observations)

    def world(self, render_mode: str | None = None):
        """A fresh PettingZoo env of the agent's world."""
        from .worlds import make_world

        return make_world(self.config, render_mode, self.layout)


def load_agent(path: str | Path, warn: Callable[[str], None] | None = None) -> LoadedAgent:
    """The greedy agent of a run directory or checkpoint file (any kind). Raises
    :class:`~trainers.runs.checkpoint.CheckpointError` (a ``ValueError``) saying what is
    wrong with the file. The run's kept map (``map.txt``) is used when there is one; ``warn``
    receives one line if the original map has changed since."""
    from .runs.checkpoint import CheckpointError, load_checkpoint
    from .runs.rundir import RunDir

    data = load_checkpoint(path)  # in the current layout (upgraded as it loads)
    kind = data.get("kind")
    if kind not in AGENT_KINDS:
        raise CheckpointError(f"{path}: unknown agent kind {kind!r} in the checkpoint")
    try:
        config = TrainConfig.from_saved(data["config"]).validate()
    except (KeyError, TypeError, ConfigError) as error:
        raise CheckpointError(f"{path}: checkpoint has no usable config ({error})") from None
    folder = Path(path) if Path(path).is_dir() else Path(path).parent
    layout = RunDir(folder).kept_layout(config.map, warn)
    network = None
    if kind == "tabular":
        act = _tabular_actor(data, config, path, layout)
    else:
        act = _network_actor(data, config, path, layout)
        network = act.network
    return LoadedAgent(kind, config, act, Path(path), layout, network)


def _network_actor(data: dict, config: TrainConfig, path, layout) -> Callable:
    from .evaluation import greedy_actor
    from .network import robot_ids
    from .q_networks import policy_network
    from .runs.checkpoint import CheckpointError

    if "network" not in data:
        members = len(data.get("specs", []))
        raise CheckpointError(
            f"{path}: holds a batch of {members} simulations in progress, not one agent; "
            "evaluate a finished simulation's file (DIR/simulations/exp<E>-seed<S>.pt)"
        )
    try:
        net = policy_network(data, config)
    except (RuntimeError, KeyError, ValueError, TypeError) as error:
        reason = str(error).strip().splitlines()[0][:160] if str(error).strip() else ""
        raise CheckpointError(f"{path}: network weights do not fit ({reason})") from None
    from .worlds import WorldSpec

    if config.layouts is not None:  # many maps: the source's robots
        from .heldout import trained_robots

        robots = trained_robots(config)
    else:
        robots = config.n_robots or (layout or WorldSpec.of(config).layout()).n_robots
    module = net.member(0)
    act = greedy_actor(module, robot_ids(config.agent_id, robots))
    act.network = module  # type: ignore[attr-defined]
    return act


def _tabular_actor(data: dict, config: TrainConfig, path, layout) -> Callable:
    import warehouse

    from .engines.tabular import greedy_table_actor, greedy_values
    from .runs.checkpoint import CheckpointError
    from .worlds import make_world

    world = make_world(config, layout=layout)
    table = warehouse.compile_transitions(world.layout, world.rewards, collect=world.collect)
    q = data["q_table"].numpy()
    if q.shape != (table.n_states, table.n_actions):
        raise CheckpointError(f"{path}: Q-table shape {tuple(q.shape)} does not fit the map")
    tried = data["tried"].numpy() if "tried" in data else None
    return greedy_table_actor(greedy_values(q, tried, config, table), table)


def run_layouts(run, split: str, count: int) -> tuple:
    """``(agent, layouts)``: the trained agent of run directory ``run`` (:func:`load_agent`)
    and the first ``count`` layouts of its source's ``split``
    (:func:`trainers.heldout.heldout_layouts`), what the benchmarks that grade a run start
    from."""
    import warehouse

    from .heldout import heldout_layouts

    agent = load_agent(run)
    return agent, heldout_layouts(warehouse.layout_source(agent.config.layouts), split, count)
