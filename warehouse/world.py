"""The world description: one frozen, validated value for everything that decides a world.

A :class:`World` holds what the rules need to step and observe a world, parsed once: the
layout (or the layout source drawn from at every reset, with its split), the observation
settings, the rewards, the step limit, the collect rule, the pieces' motion and what a robot
that finished does. The PettingZoo env, the Gymnasium vector env, the solvers and the trainers
take it; the keyword API (``warehouse.parallel_env(map=..., vision=...)``) builds one through
:meth:`World.of`, whose signature is the one statement of the world's arguments::

    >>> import warehouse
    >>> world = warehouse.World.of(map="simple_3", vision=3)
    >>> world.observation_size, world.n_actions
    (32, 4)
    >>> env = warehouse.parallel_env(world=world)

Bad values raise ``ValueError`` (a bad map :class:`~warehouse.maps.MapError`, a bad source
:class:`~warehouse.layouts.LayoutSourceError`), one line naming the argument.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from typing import Any

import numpy as np

from .layouts import SPLITS, GeneratorSource, LayoutSource, LayoutSpec, layout_source
from .maps import load_map
from .types import (
    COLLECT_MODES,
    Layout,
    ObservationConfig,
    Rewards,
    check_capacity,
    n_actions,
    observation_max_of,
)

#: The step limit when neither ``max_steps`` nor ``max_cycles`` is given (thesis Table 4.3).
DEFAULT_MAX_STEPS = 500
#: What a robot that finished does until the episode ends (see ``WarehouseEnv``).
FINISHED_MODES = ("leave", "stay")
#: The map when neither ``map`` nor ``layouts`` is given.
DEFAULT_MAP = "simple_3"


@dataclass(frozen=True)
class World:
    """Everything that decides a world's transitions and observations, validated.

    Build one with :meth:`World.of` (the keyword arguments of ``warehouse.parallel_env``) or
    directly from its parts; either way :meth:`__post_init__` checks it.
    """

    layout: Layout
    """The map played (with ``n_robots`` applied); with a ``source``, its level 0 of
    ``split`` (which may have fewer robots than the source's most, :attr:`n_robots`)."""
    source: LayoutSource | None = None
    """The layouts drawn from at every reset, or None for the one ``layout``."""
    split: str = "train"
    """The split a generator source draws from: ``"train"``, ``"validation"`` or ``"test"``."""
    observation: ObservationConfig = ObservationConfig()
    """What each robot observes (docs/RULES.md sections 3 and 10.4)."""
    rewards: Rewards = Rewards()
    """The terms of Eq. 3.1 (docs/RULES.md section 2)."""
    max_steps: int = DEFAULT_MAX_STEPS
    """The step limit: a robot still out when the world's step count reaches it is truncated."""
    collect: str = "step"
    """``"step"`` (entering a piece's cell collects it) or ``"action"`` (only COLLECT does)."""
    piece_motion: float = 0.0
    """The probability that each piece in the world moves after a step (section 10.2)."""
    finished: str = "leave"
    """What a robot that finished does in the PettingZoo env: ``"leave"`` or ``"stay"``."""
    capacity: int | None = None
    """The most pieces a robot carries (pickup and delivery, docs/RULES.md section 10.5), or
    None: unlimited, the thesis's rule."""
    robot_slots: int | None = None
    """With a ``source``: robots of every world beyond the source's most (the extra ones
    absent in every level, docs/RULES.md section 10.7), or None for the source's most."""

    def __post_init__(self) -> None:
        if not isinstance(self.layout, Layout):
            raise ValueError(f"layout must be a Layout, got {type(self.layout).__name__}")
        if self.split not in SPLITS:
            raise ValueError(f"split must be 'train', 'validation' or 'test', got {self.split!r}")
        if self.collect not in COLLECT_MODES:
            raise ValueError(f"collect must be 'step' or 'action', got {self.collect!r}")
        if self.finished not in FINISHED_MODES:
            raise ValueError(f"finished must be 'leave' or 'stay', got {self.finished!r}")
        _positive_int("max_steps", self.max_steps)
        check_capacity(self.capacity)
        p = self.piece_motion
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0 <= p <= 1:
            raise ValueError(f"piece_motion must be a probability in [0, 1], got {p!r}")
        if not isinstance(self.rewards, Rewards):
            raise ValueError(f"rewards must be a Rewards, got {type(self.rewards).__name__}")
        if not isinstance(self.observation, ObservationConfig):
            raise ValueError(
                f"observation must be an ObservationConfig, got {type(self.observation).__name__}"
            )
        if self.robot_slots is not None and (
            self.source is None or self.robot_slots < self.source.n_robots
        ):
            raise ValueError(
                "robot_slots needs a layout source and at least its most robots, got "
                f"{self.robot_slots}"
            )
        if self.source is None:
            self.observation.check(self.layout)
            return
        if self.layout.n_robots > self.source.n_robots:
            raise ValueError(
                f"the layout has {self.layout.n_robots} robots, the layouts "
                f"{self.source.spec} {self.source.n_robots}"
            )
        config, (rows, cols) = self.observation, self.source.max_shape
        if config.agnostic and (
            rows > config.max_rows or cols > config.max_cols or self.max_pieces > config.max_pieces
        ):
            raise ValueError(
                f"layouts {self.source.spec} reach {rows}x{cols} with {self.max_pieces} pieces, "
                f"beyond the agnostic observation's maximum {config.max_rows}x{config.max_cols} "
                f"with {config.max_pieces} pieces (raise observation_max)"
            )

    # -- the keyword API ------------------------------------------------------------------

    @classmethod
    def of(
        cls,
        map: str | Layout | None = None,
        vision: int = 3,
        max_steps: int | None = None,
        n_robots: int | None = None,
        rewards: Rewards | dict | None = None,
        pieces_array: bool = True,
        position: bool = True,
        finished: str = "leave",
        max_cycles: int | None = None,
        layouts: LayoutSpec | None = None,
        split: str = "train",
        observation: str = "thesis",
        observation_max: tuple[int, int, int] | str | None = None,
        piece_motion: float = 0.0,
        collect: str = "step",
        capacity: int | None = None,
        trail: int = 0,
    ) -> World:
        """The world of these keyword arguments (documented in ``help(warehouse.env)``,
        Arguments): the one place they are read."""
        if split not in SPLITS:
            raise ValueError(f"split must be 'train', 'validation' or 'test', got {split!r}")
        rows, cols, pieces = observation_max_of(observation_max)
        config = ObservationConfig(
            vision, bool(pieces_array), bool(position), observation, rows, cols, pieces, trail
        )
        source, slots = None, None
        if layouts is not None:
            source = layout_source(layouts)
            if n_robots is not None and _positive_int("n_robots", n_robots) < source.n_robots:
                raise ValueError(
                    f"n_robots={n_robots} is fewer than the layouts' {source.n_robots} robots "
                    "(with layouts, n_robots is the robots of every world: at least the most "
                    "a layout has; the extra ones are absent)"
                )
            slots = n_robots if n_robots is not None and n_robots > source.n_robots else None
            layout = source.layout(0, split)
        else:
            layout = load_map(DEFAULT_MAP if map is None else map)
            if n_robots is not None:
                layout = layout.with_robots(_positive_int("n_robots", n_robots))
        return cls(
            layout,
            source,
            split,
            config,
            _rewards(rewards),
            _step_limit(max_steps, max_cycles),
            collect,
            _probability(piece_motion),
            finished,
            check_capacity(capacity),
            slots,
        )

    def options(self) -> dict[str, Any]:
        """The keyword arguments of :meth:`of` that give this world again (the layout as a
        :class:`Layout`, the source as its object)."""
        config = self.observation
        return {
            "map": None if self.source is not None else self.layout,
            "vision": config.vision,
            "max_steps": self.max_steps,
            "n_robots": self.robot_slots,
            "rewards": self.rewards,
            "pieces_array": config.pieces_array,
            "position": config.position,
            "finished": self.finished,
            "layouts": self.source,
            "split": self.split,
            "observation": config.kind,
            "observation_max": (config.max_rows, config.max_cols, config.max_pieces),
            "piece_motion": self.piece_motion,
            "collect": self.collect,
            "capacity": self.capacity,
            "trail": config.trail,
        }

    def replace(self, **changes: Any) -> World:
        """This world with some keyword arguments of :meth:`of` changed, validated again."""
        unknown = set(changes) - set(WORLD_ARGUMENTS)
        if unknown:
            raise TypeError(f"unknown world argument(s): {', '.join(sorted(unknown))}")
        options = self.options()
        if "layouts" in changes or "map" in changes:
            options["map" if "layouts" in changes else "layouts"] = None
            options["n_robots"] = None  # the robot slots were the old source's
        if "max_cycles" in changes:
            options.pop("max_steps")
        return World.of(**{**options, **changes})

    # -- what follows from it --------------------------------------------------------------

    @property
    def n_robots(self) -> int:
        """The robots of every episode's world: the map's, or the source's most (a level
        with fewer has the others absent, docs/RULES.md section 10.7)."""
        if self.source is None:
            return self.layout.n_robots
        return self.robot_slots or self.source.n_robots

    @property
    def robot_range(self) -> tuple[int, int]:
        """(fewest, most) robots of an episode's layout."""
        if self.source is None:
            return (self.n_robots, self.n_robots)
        return (self.source.robot_range[0], self.n_robots)

    @property
    def n_actions(self) -> int:
        """4 moves, and COLLECT under ``collect="action"``."""
        return n_actions(self.collect)

    @property
    def max_pieces(self) -> int:
        """The piece slots of every episode's state: the source's largest piece count."""
        return self.source.max_pieces if self.source is not None else self.layout.n_pieces

    @property
    def max_shape(self) -> tuple[int, int]:
        """The largest grid an episode plays: the map's, or the source's largest."""
        return self.source.max_shape if self.source is not None else self.layout.shape

    @property
    def observation_size(self) -> int:
        """Length D of each robot's observation, the same for every episode."""
        return self.observation.size(self.layout, self.n_robots, self.max_pieces)

    @property
    def moving(self) -> bool:
        """Whether pieces move (``piece_motion > 0``)."""
        return self.piece_motion > 0

    @property
    def dynamic(self) -> bool:
        """Whether episodes differ: a layout source or moving pieces."""
        return self.source is not None or self.moving

    def levels_in(self) -> int:
        """How many distinct layouts an episode draws from (1 without a source)."""
        return 1 if self.source is None else self.source.levels_in(self.split)

    def level(self, level: int) -> Layout:
        """Layout ``level`` of the split (the one layout without a source)."""
        return self.layout if self.source is None else self.source.layout(level, self.split)

    def draw(self, rng: np.random.Generator) -> tuple[int, Layout]:
        """One episode's level and layout, drawn uniformly from ``rng`` (one integer): the
        one draw of a level, for every adapter that owns a random stream."""
        level = int(rng.integers(self.levels_in()))
        return level, self.level(level)

    def pool(self, count: int) -> list[Layout]:
        """The first ``count`` levels of the split (a fixed set: the vector env's pool, the
        held-out layouts); a generator source without ``:n`` is read as ``:n{count}``."""
        if self.source is None:
            return [self.layout]
        return self.source.first(min(count, self.source.levels_in(self.split)), self.split)

    def with_pool(self, count: int) -> World:
        """This world with a generator source cut to its first ``count`` levels per split
        where it names no ``:n`` (as the vector env draws)."""
        if isinstance(self.source, GeneratorSource) and self.source.levels is None:
            return dataclasses.replace(self, source=dataclasses.replace(self.source, levels=count))
        return self


#: The world's keyword arguments, in :meth:`World.of`'s order, as signature parameters: the
#: adapters compose their own signatures from these (no signature is written twice).
WORLD_ARGUMENTS: dict[str, inspect.Parameter] = {
    name: parameter
    for name, parameter in inspect.signature(World.of).parameters.items()
    if name != "cls"
}


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _probability(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise ValueError(f"piece_motion must be a probability in [0, 1], got {value!r}")
    return float(value)


def _step_limit(max_steps: int | None, max_cycles: int | None) -> int:
    """``max_steps``, or its PettingZoo name ``max_cycles``; they must agree when both are
    given; 500 when neither is."""
    if max_steps is None and max_cycles is None:
        return DEFAULT_MAX_STEPS
    if max_cycles is None:
        return _positive_int("max_steps", max_steps)
    cycles = _positive_int("max_cycles", max_cycles)
    if max_steps is not None and _positive_int("max_steps", max_steps) != cycles:
        raise ValueError(
            f"max_steps={max_steps!r} and max_cycles={max_cycles!r} disagree: they name the "
            "same step limit; give one of them"
        )
    return cycles


def _rewards(rewards: Rewards | dict | None) -> Rewards:
    if rewards is None:
        return Rewards()
    if isinstance(rewards, Rewards):
        return rewards
    if isinstance(rewards, dict):
        try:
            return Rewards(**rewards)
        except TypeError as error:
            raise ValueError(f"bad rewards {rewards!r}: {error}") from None
    raise ValueError(f"rewards must be a Rewards or a dict, got {type(rewards).__name__}")


def world_of(arguments: dict[str, Any], world: World | None) -> World:
    """The :class:`World` of an adapter's bound ``arguments``: ``world`` when given (then no
    world argument may be given beside it), else :meth:`World.of` of the world arguments."""
    given = {name: value for name, value in arguments.items() if name in WORLD_ARGUMENTS}
    if world is None:
        return World.of(**given)
    if not isinstance(world, World):
        raise ValueError(f"world must be a warehouse.World, got {type(world).__name__}")
    if given:
        raise ValueError(
            f"give world= or the world's arguments, not both (got {', '.join(sorted(given))}; "
            "world.replace(...) changes a world)"
        )
    return world


def compose_signature(
    first: list[inspect.Parameter], names: list[str], own: dict[str, inspect.Parameter]
) -> inspect.Signature:
    """An adapter's signature: ``first`` (e.g. ``self``), then ``names`` in their order, each
    the world's parameter (:data:`WORLD_ARGUMENTS`) or the adapter's own (``own``)."""
    table = {**WORLD_ARGUMENTS, **own}
    parameters = [
        table[name].replace(kind=inspect.Parameter.POSITIONAL_OR_KEYWORD) for name in names
    ]
    return inspect.Signature(first + parameters)


__all__ = [
    "DEFAULT_MAP",
    "DEFAULT_MAX_STEPS",
    "FINISHED_MODES",
    "WORLD_ARGUMENTS",
    "World",
    "compose_signature",
    "world_of",
]
