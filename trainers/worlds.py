"""Settings -> world, in one place: every engine, evaluation and experiment builds its world here.

``make_world(config)`` is the PettingZoo env a :class:`~trainers.config.TrainConfig` trains on;
``WorldSpec`` is the same settings as a record, for the batched engine's worlds and the
experiments' simulations.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import warehouse

from .config import ConfigError, TrainConfig


@dataclass(frozen=True)
class WorldSpec:
    """One world's settings: map (bundled name or file path) and observation switches.

    ``kept``: the layout to play instead of loading ``map`` (a run's kept copy, which stays
    right when the file is edited or moved); it is not part of the settings (``as_dict``)."""

    map: str
    vision: int = 3
    pieces_array: bool = True
    position: bool = True
    max_steps: int = 500
    n_robots: int | None = None
    collect: str = "step"
    observation: str = "thesis"
    observation_max: str = "10x10:p5"
    capacity: int | None = None
    trail: int = 0
    kept: warehouse.Layout | None = field(default=None, compare=False, repr=False)

    @classmethod
    def of(cls, config: TrainConfig, kept: warehouse.Layout | None = None) -> WorldSpec:
        return cls(
            config.map,
            config.vision,
            config.pieces_array,
            config.position,
            config.max_steps,
            config.n_robots,
            config.collect,
            config.observation,
            config.observation_max,
            config.capacity,
            config.trail,
            kept,
        )

    def as_dict(self) -> dict:
        """The settings as plain data (``kept`` left out, and the observation fields when
        they are the thesis's: the records of runs that predate them stay the same)."""
        settings = asdict(self)
        settings.pop("kept")
        if not self.trail:  # the records of runs that predate it stay the same
            settings.pop("trail")
        if self.capacity is None:  # the records of runs that predate it stay the same
            settings.pop("capacity")
        if self.observation == "thesis":
            settings.pop("observation")
            settings.pop("observation_max")
        return settings

    def world(self, layout: warehouse.Layout | None = None) -> warehouse.World:
        """These settings as the world description (on ``layout``, else ``kept``, instead of
        loading ``map``, when given); a bad map or observation raises :class:`ConfigError`."""
        layout = self.kept if layout is None else layout
        try:
            return warehouse.World.of(
                map=self.map if layout is None else layout,
                vision=self.vision,
                max_steps=self.max_steps,
                n_robots=self.n_robots,
                pieces_array=self.pieces_array,
                position=self.position,
                collect=self.collect,
                observation=self.observation,
                observation_max=self.observation_max,
                capacity=self.capacity,
                trail=self.trail,
            )
        except warehouse.MapError as error:
            raise ConfigError(f"map: {error}") from None
        except ValueError as error:  # an agnostic observation smaller than the map
            raise ConfigError(f"observation: {error}") from None

    def observation_config(self) -> warehouse.ObservationConfig:
        """The world's observation settings."""
        rows, cols, pieces = warehouse.types.observation_max_of(self.observation_max)
        return warehouse.ObservationConfig(
            self.vision,
            self.pieces_array,
            self.position,
            self.observation,
            rows,
            cols,
            pieces,
            self.trail,
        )

    def build(
        self, render_mode: str | None = None, layout: warehouse.Layout | None = None
    ) -> warehouse.WarehouseEnv:
        """The PettingZoo env of these settings (:meth:`world`)."""
        return warehouse.parallel_env(world=self.world(layout), render_mode=render_mode)

    def layout(self) -> warehouse.Layout:
        layout = warehouse.load_map(self.map) if self.kept is None else self.kept
        return layout if self.n_robots is None else layout.with_robots(self.n_robots)


@dataclass(frozen=True)
class ManyMapsSpec:
    """The worlds of a many-maps run (``TrainConfig.layouts``): ``envs`` worlds (of the
    source's robots: one, or a fleet's),
    each episode a level of ``layouts``' training split (:mod:`trainers.engines.levels`),
    observed with the run's observation settings; ``seed`` is the run's (the levels and the
    pieces' moves come from ``seed + LAYOUT_SEED``); ``episodes_started``, the most episodes
    the run can start (its episodes, and one per world and step of its last collector
    batch), sizes an unlimited pool."""

    layouts: Any
    envs: int
    vision: int = 3
    pieces_array: bool = True
    position: bool = True
    max_steps: int = 500
    collect: str = "step"
    observation: str = "agnostic"
    observation_max: str = "10x10:p5"
    piece_motion: float = 0.0
    episodes_started: int = 500
    seed: int = 0
    curriculum: tuple = ()
    """``()`` for uniform levels, else the PLR settings ``(replay, staleness, temperature,
    score, robust)`` (:class:`~trainers.engines.curriculum.PrioritisedLevels`)."""
    trail: int = 0
    """The agnostic observation's trail of the last K cells (0: none)."""

    @classmethod
    def of(cls, config: TrainConfig) -> ManyMapsSpec:
        plr = config.curriculum == "plr"
        return cls(
            config.layouts,
            config.envs,
            config.vision,
            config.pieces_array,
            config.position,
            config.max_steps,
            config.collect,
            config.observation,
            config.observation_max,
            config.piece_motion,
            config.episodes + config.envs * (config.frames_per_batch + 1),
            config.seed,
            (
                config.plr_replay,
                config.plr_staleness,
                config.plr_temperature,
                config.plr_score,
                config.plr_robust,
            )  # fmt: skip
            if plr
            else (),
            config.trail,
        )

    def source(self) -> warehouse.layouts.LayoutSource:
        """The layout source; a bad one raises :class:`ConfigError`."""
        try:
            return warehouse.layout_source(self.layouts)
        except (ValueError, warehouse.MapError) as error:
            raise ConfigError(f"layouts: {error}") from None

    def world(self, split: str = "train") -> warehouse.World:
        """One world of these settings over the layout source's ``split`` (a new level each
        reset, as ``warehouse.parallel_env(layouts=...)`` draws them); a bad source or
        observation raises :class:`ConfigError`."""
        try:
            return warehouse.World.of(
                layouts=self.layouts, split=split, vision=self.vision,
                max_steps=self.max_steps, pieces_array=self.pieces_array,
                position=self.position, collect=self.collect, observation=self.observation,
                observation_max=self.observation_max, piece_motion=self.piece_motion,
                trail=self.trail,
            )  # fmt: skip
        except (ValueError, warehouse.MapError) as error:
            raise ConfigError(f"layouts: {error}") from None

    def observation_config(self) -> warehouse.ObservationConfig:
        return WorldSpec(
            "", self.vision, self.pieces_array, self.position,
            observation=self.observation, observation_max=self.observation_max,
            trail=self.trail,
        ).observation_config()  # fmt: skip


def make_world(
    config: TrainConfig,
    render_mode: str | None = None,
    layout: warehouse.Layout | None = None,
) -> warehouse.WarehouseEnv:
    """The PettingZoo env ``config`` trains on (raises :class:`ConfigError` for a bad map);
    ``layout`` replaces the map file (a run's kept copy). With a layout source
    (``config.layouts``) and no ``layout``: one env over the source's training split, a new
    level each reset."""
    if config.layouts is not None and layout is None:
        world = ManyMapsSpec.of(config).world()
        return warehouse.parallel_env(world=world, render_mode=render_mode)
    return WorldSpec.of(config).build(render_mode, layout)


def check_robots(config: TrainConfig, robots: int) -> None:
    """The team learners need a fleet and the Q-table one robot; raises
    :class:`ConfigError` otherwise."""
    if config.agent == "tabular" and robots != 1:
        raise ConfigError(
            f"agent = tabular supports one robot; {config.map} has {robots} (use a network "
            "agent, or n_robots = 1)"
        )
    if config.agent in ("vdn", "qmix") and robots == 1:
        raise ConfigError(
            f"agent = {config.agent} learns a team value and needs several robots; "
            f"{config.map} has one (use agent = dqn, or n_robots = 2 or more)"
        )
    if config.agent == "mappo" and robots == 1:
        raise ConfigError(
            f"agent = mappo's critic reads the team's state and needs several robots; "
            f"{config.map} has one (use agent = ippo, PPO for one robot, or n_robots = 2 "
            "or more)"
        )
