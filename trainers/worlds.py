"""Settings -> world, in one place: every engine, evaluation and experiment builds its world here.

``make_world(config)`` is the PettingZoo env a :class:`~trainers.config.TrainConfig` trains on;
``WorldSpec`` is the same settings as a record, for the batched engine's worlds and the
experiments' simulations.
"""

from __future__ import annotations

from dataclasses import dataclass

import warehouse

from .config import ConfigError, TrainConfig


@dataclass(frozen=True)
class WorldSpec:
    """One world's settings: map (bundled name or file path) and observation switches."""

    map: str
    vision: int = 3
    pieces_array: bool = True
    position: bool = True
    max_steps: int = 500
    n_robots: int | None = None
    collect: str = "step"

    @classmethod
    def of(cls, config: TrainConfig) -> WorldSpec:
        return cls(
            config.map,
            config.vision,
            config.pieces_array,
            config.position,
            config.max_steps,
            config.n_robots,
            config.collect,
        )

    def build(
        self, render_mode: str | None = None, layout: warehouse.Layout | None = None
    ) -> warehouse.WarehouseEnv:
        """The PettingZoo env of these settings (on ``layout`` instead of loading ``map``, when
        given: a run's kept copy); a bad map raises :class:`ConfigError`."""
        try:
            return warehouse.parallel_env(
                map=self.map if layout is None else layout,
                vision=self.vision,
                max_steps=self.max_steps,
                n_robots=self.n_robots,
                pieces_array=self.pieces_array,
                position=self.position,
                render_mode=render_mode,
                collect=self.collect,
            )
        except warehouse.MapError as error:
            raise ConfigError(f"map: {error}") from None

    def layout(self) -> warehouse.Layout:
        layout = warehouse.load_map(self.map)
        return layout if self.n_robots is None else layout.with_robots(self.n_robots)


def make_world(
    config: TrainConfig,
    render_mode: str | None = None,
    layout: warehouse.Layout | None = None,
) -> warehouse.WarehouseEnv:
    """The PettingZoo env ``config`` trains on (raises :class:`ConfigError` for a bad map);
    ``layout`` replaces the map file (a run's kept copy)."""
    return WorldSpec.of(config).build(render_mode, layout)
