"""The suites of experiments and the options of a reproduction.

``EXPERIMENTS`` (the "thesis" suite) maps an experiment id to its map, vision and the thesis's
published figures (Tables 5.1 and 5.2; docs/RULES.md, "Published results"). The "fleets" suite
is the four fleet maps of up to four robots (``FLEET_MAPS``, by name) x the learners dqn, vdn
and qmix, numbered from 1 in that order, then the larger fleets with IPPO over 16 worlds and
four times the episodes (``LARGE_FLEET_ROWS``, 13 and 14), then the four maps again with the
actor-critics ippo and mappo (``PPO_FLEET_ROWS``, 15 to 22), all with 5x5 vision
(``FLEET_VISION``; docs/FLEETS.md says why) (``suite("fleets")``). The Q-learners' rows train
with the reproduction's agent settings (the fleets preset unless told otherwise), the
actor-critics' with their own (``ReproduceOptions.ppo_agent``, the ppo preset unless told
otherwise), each row with its own worlds and episodes on top (:meth:`Experiment.settings`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from ..config import (
    PPO_AGENTS,
    PPO_FIELDS,
    PPO_READS,
    QMIX_FIELDS,
    ConfigError,
    TrainConfig,
    fields_where,
)
from ..errors import require_tensorboard
from ..worlds import WorldSpec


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
    agent: str = "dqn"
    """The learner (fleets: dqn, vdn, qmix, ippo or mappo)."""
    envs: int | None = None
    """Worlds each of its simulations trains on (None: its learner's settings' ``envs``)."""
    episodes_scale: int = 1
    """Its episodes per simulation as a multiple of the suite's (``--episodes``)."""

    def settings(self, config: TrainConfig) -> TrainConfig:
        """``config`` (its learner's settings) with this row's own worlds and episodes."""
        return config.replace(
            envs=config.envs if self.envs is None else self.envs,
            episodes=config.episodes * self.episodes_scale,
        )

    def world(self, config: TrainConfig) -> WorldSpec:
        """The world this experiment's simulations train on, with ``config``'s observation."""
        return WorldSpec(
            self.map, self.vision, config.pieces_array, config.position, config.max_steps,
            collect=config.collect, observation=config.observation,
            observation_max=config.observation_max, trail=config.trail,
        )  # fmt: skip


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

SUITES = ("thesis", "fleets", "generated")
#: The generated suite's maps come from generator seeds GENERATED_SEED, GENERATED_SEED + 1,
#: ...; seeds below it (0-99) are the ones the strong preset was tuned on (docs/SCIENCE.md).
GENERATED_SEED = 1000
#: Sizes (rows and columns each) and piece counts of the generated suite, both ends included.
GENERATED_SIZES = (5, 10)
GENERATED_PIECES = (1, 5)
GENERATED_MAPS = 20
FLEET_AGENTS = ("dqn", "vdn", "qmix")
#: The fleets suite's maps, each with every learner (experiments 1-12, in this order) ...
FLEET_MAPS = ("fleet_3", "fleet_4", "fleet_corridor", "fleet_split")
#: ... then the larger fleets (13 and 14): six robots on 12x12 (exact team optimum) and eight
#: on 16x16 (a plan and a bound), with the learner that delivers on both (docs/FLEETS.md,
#: "Larger fleets"): IPPO with the actor-critic rows' settings over ``LARGE_FLEET_WORLDS``
#: batched worlds, ``LARGE_FLEET_EPISODES_SCALE`` times the suite's episodes (until
#: 2026-12-24: QMIX with the others' settings, 0 of 3 on both).
LARGE_FLEET_ROWS = (("fleet_6", "ippo"), ("fleet_8", "ippo"))
LARGE_FLEET_WORLDS = 16
LARGE_FLEET_EPISODES_SCALE = 4
#: ... then the four maps with the actor-critics (15-22), each experiment's seeds a batch of
#: the batched engine as the Q-learners' are (each member on-policy, its own steps only).
PPO_FLEET_ROWS = tuple((m, a) for m in FLEET_MAPS for a in PPO_AGENTS)
#: The fleets suite's vision: with 3x3 two robots two cells apart cannot see each other, and
#: greedy robots that aim at the same cell (a junction, the goal) refuse each other forever.
FLEET_VISION = 5


def generated_maps(count: int = GENERATED_MAPS, first_seed: int = GENERATED_SEED) -> list[str]:
    """The names of ``count`` generated single-robot maps (loadable by name): map i has
    generator seed ``first_seed + i``, and that seed also draws its size (rows and columns
    in 5..10) and piece count (1..5)."""
    import numpy as np

    import warehouse

    names = []
    for seed in range(first_seed, first_seed + count):
        rng = np.random.default_rng(seed)
        rows, cols = (int(x) for x in rng.integers(GENERATED_SIZES[0], GENERATED_SIZES[1] + 1, 2))
        pieces = int(rng.integers(GENERATED_PIECES[0], GENERATED_PIECES[1] + 1))
        names.append(warehouse.generate_map(rows, cols, pieces, seed=seed).name)
    return names


def suite(name: str, maps: int = GENERATED_MAPS) -> dict[int, Experiment]:
    """The experiments of suite ``name`` by id (``maps``: the generated suite's map count;
    its experiment 2i - 1 is map i with 3x3 vision, 2i the same map without)."""
    if name == "thesis":
        return EXPERIMENTS
    if name == "generated":
        pairs = [(m, v) for m in generated_maps(maps) for v in (3, 0)]
        return {
            i: Experiment(i, m, v, None, None, None, "") for i, (m, v) in enumerate(pairs, start=1)
        }
    if name != "fleets":
        raise ConfigError(f"suite must be one of {', '.join(SUITES)}; got {name!r}")
    rows = [(m, a, None, 1) for m in FLEET_MAPS for a in FLEET_AGENTS]
    rows += [(m, a, LARGE_FLEET_WORLDS, LARGE_FLEET_EPISODES_SCALE) for m, a in LARGE_FLEET_ROWS]
    rows += [(m, a, None, 1) for m, a in PPO_FLEET_ROWS]
    return {
        i: Experiment(i, m, FLEET_VISION, None, None, None, "", agent, envs, scale)
        for i, (m, agent, envs, scale) in enumerate(rows, start=1)
    }


#: Agent fields that decide a reproduction's numbers; a resumed run must not change them: the
#: learning fields of the network agents (the reproduction trains them).
AGENT_FIELDS = fields_where("learning", ("all", "network", "qmix"))
#: The fields that decide the actor-critic rows' numbers (``ReproduceOptions.ppo_agent``).
PPO_SETTINGS = tuple(
    name
    for name in fields_where("learning")
    if name in PPO_READS or name in PPO_FIELDS or name == "mixing_state"
)
#: Why a reproduction decides a field itself (a ``--config`` file naming one is refused): every
#: field that is not one of ``AGENT_FIELDS`` (tested: the two cover every field, once).
DECIDED_FIELDS = {
    "map": "each experiment has its map",
    "layouts": "each experiment has its map",
    "vision": "each experiment has its vision",
    "seed": "the seeds are 0..--seeds - 1",
    "n_robots": "each map has its robots",
    "episodes": "use --episodes",
    "agent": "each experiment has its learner (the thesis suite: dqn)",
    "engine": "the reproduction runs the batched engine",
    "out": "use --out",
    "checkpoint_every": "use --checkpoint-every",
    "tensorboard": "use --tensorboard",
    "quiet": "not used by the reproduction",
    "plot": "not used by the reproduction (it draws its own figures)",
    "tabular_lr": "the reproduction trains the DQN agent",
    "tabular_init": "the reproduction trains the DQN agent",
    "ppo_epochs": "the actor-critic rows of the fleets suite train with the ppo preset",
    "clip_epsilon": "the actor-critic rows of the fleets suite train with the ppo preset",
    "entropy_coef": "the actor-critic rows of the fleets suite train with the ppo preset",
    "gae_lambda": "the actor-critic rows of the fleets suite train with the ppo preset",
    "supervised_loss": "the reproduction trains the reinforcement learners (the supervised "
    "ceiling: benchmarks/supervised_ceiling.py)",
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

    experiments: list[int] | None = None
    """Experiment ids of the suite; None runs all of them."""
    suite: str = "thesis"
    """"thesis" (Table 4.2), "fleets" (the bundled fleet maps x dqn, vdn, qmix, ippo, mappo) or
    "generated" (``maps`` generated single-robot maps, each with 3x3 vision and without)."""
    maps: int | None = None
    """Maps of the generated suite (None: 20); only for that suite."""
    seeds: int = 10
    """Simulations per experiment, seeds 0..seeds - 1."""
    episodes: int = 500
    """Episodes per simulation."""
    out: Path = Path("reproduction")
    """Output folder."""
    agent: TrainConfig = field(default_factory=TrainConfig)
    """Agent settings of the Q-network rows (only ``AGENT_FIELDS`` are used)."""
    ppo_agent: TrainConfig | None = None
    """Agent settings of the fleets suite's actor-critic rows (only ``PPO_SETTINGS`` are
    used; None: the ppo preset)."""
    jobs: int = 2
    """Processes, one batch of simulations each."""
    checkpoint_every: int = 100
    """Episodes (of a batch's slowest simulation) between checkpoints of a running batch."""
    simulations_per_batch: int | None = None
    """Simulations per batch; None splits the pending simulations into ``jobs`` batches (not
    ``TrainConfig.batch_size``, a minibatch of transitions)."""
    tensorboard: bool = False
    """Log each simulation's scalars to ``out/tensorboard/exp<E>-seed<S>``."""
    address: str | None = None
    """Run the batches as Ray tasks on the cluster at this address ("auto" or HOST:PORT,
    as ``ray.init`` takes it) instead of a local process pool; ``out`` must then be a
    folder every node of the cluster reads and writes. The batches are the pool's (``jobs``
    and ``simulations_per_batch`` decide them), so the results are the same."""

    @property
    def table(self) -> dict[int, Experiment]:
        """The suite's experiments by id."""
        return suite(self.suite, self.maps or GENERATED_MAPS)

    def validate(self) -> ReproduceOptions:
        if self.maps is not None:
            if self.suite != "generated":
                raise ConfigError(f"maps is for the generated suite, not {self.suite}")
            if isinstance(self.maps, bool) or not isinstance(self.maps, int) or self.maps < 1:
                raise ConfigError(f"maps must be an integer >= 1, got {self.maps!r}")
        if self.suite not in SUITES:
            raise ConfigError(f"suite must be one of {', '.join(SUITES)}; got {self.suite!r}")
        table = self.table
        if self.experiments is None:
            self.experiments = list(table)
        unknown = [e for e in self.experiments if e not in table]
        if unknown or not self.experiments:
            raise ConfigError(
                f"experiments must be ids from 1 to {len(table)} of the {self.suite} suite, "
                f"got {self.experiments}"
            )
        if self.address is not None and (not isinstance(self.address, str) or not self.address):
            raise ConfigError(f"address must be auto or HOST:PORT, got {self.address!r}")
        for name in ("seeds", "episodes", "jobs", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        per_batch = self.simulations_per_batch
        if per_batch is not None and (
            isinstance(per_batch, bool) or not isinstance(per_batch, int) or per_batch < 1
        ):
            raise ConfigError(f"simulations_per_batch must be an integer >= 1, got {per_batch!r}")
        self.agent = self.agent.replace(
            episodes=self.episodes, checkpoint_every=self.checkpoint_every, engine="batched"
        )
        if self.agent.agent != "dqn":
            raise ConfigError("each experiment names its learner; agent cannot be set")
        self.agent.for_agent("dqn").validate()
        learners = sorted({table[e].agent for e in self.experiments})
        defaults = TrainConfig()
        in_suite = {x.agent for x in table.values()}  # a folder's settings cover its suite
        for name in QMIX_FIELDS:
            if getattr(self.agent, name) != getattr(defaults, name) and "qmix" not in in_suite:
                raise ConfigError(f"{name} is used by agent = qmix only; this suite has none")
        if self.suite == "fleets":
            ppo = self.ppo_agent or TrainConfig.preset("ppo", agent=PPO_AGENTS[0])
            self.ppo_agent = ppo.replace(
                episodes=self.episodes, checkpoint_every=self.checkpoint_every, engine="batched"
            )
        elif self.ppo_agent is not None:
            raise ConfigError(f"ppo_agent is for the fleets suite, not {self.suite}")
        for learner in learners:
            try:
                self.learner_config(learner).validate()
            except ConfigError as error:
                raise ConfigError(f"the {learner} experiments: {error}") from None
        if self.tensorboard:
            require_tensorboard("--tensorboard")
        return self

    def learner_config(self, learner: str) -> TrainConfig:
        """The settings ``learner``'s rows train with (after :meth:`validate`): the
        actor-critics' own, or the agent settings for that learner."""
        if learner in PPO_AGENTS:
            assert self.ppo_agent is not None, "validate() first"
            return self.ppo_agent.replace(agent=learner)
        return self.agent.for_agent(learner)

    def settings(self) -> dict:
        """What decides the numbers (a resumed reproduction must keep it)."""
        settings = {
            "episodes": self.episodes,
            "agent": {k: getattr(self.agent, k) for k in AGENT_FIELDS},
        }
        if self.suite != "thesis":  # the thesis suite's files predate the field
            settings["suite"] = self.suite
        if self.suite == "generated":
            settings["maps"] = self.maps or GENERATED_MAPS
        if self.suite == "fleets" and self.ppo_agent is not None:
            settings["ppo_agent"] = {k: getattr(self.ppo_agent, k) for k in PPO_SETTINGS}
        if self.suite == "fleets":  # the rows with a learner, worlds or episodes of their own
            settings["large_fleets"] = [
                [x.map, x.agent, x.envs, x.episodes_scale]
                for x in self.table.values()
                if (x.map, x.agent) in LARGE_FLEET_ROWS
            ]
        return settings


__all__ = [
    "AGENT_FIELDS",
    "EXPERIMENTS",
    "LARGE_FLEET_ROWS",
    "PPO_FLEET_ROWS",
    "PPO_SETTINGS",
    "Experiment",
    "GENERATED_SEED",
    "ReproduceOptions",
    "SUITES",
    "agent_config",
    "generated_maps",
    "suite",
]
