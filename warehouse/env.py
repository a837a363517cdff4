"""The PettingZoo adapter: a thin stateful shell over :mod:`warehouse.rules`.

The rules, rewards and observation it serves are stated in docs/RULES.md; what a user needs
(spaces, rewards, episode end, arguments, versions) is the docstring of :class:`WarehouseEnv`,
which :func:`parallel_env`, :func:`raw_env` and :func:`env` share (``help(warehouse.env)``).

Example::

    >>> import warehouse
    >>> env = warehouse.parallel_env(map="simple_3")
    >>> obs, infos = env.reset(seed=0)
    >>> obs["robot_0"].shape
    (32,)
    >>> obs, rewards, terms, truncs, infos = env.step({"robot_0": warehouse.RIGHT})
    >>> float(rewards["robot_0"])
    -1.0
"""

from __future__ import annotations

import dataclasses
import inspect
import operator
import warnings
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv

from .fleet_tables import FleetStepper, fleet_tables
from .layouts import LayoutSource
from .maps import load_map
from .solver import optimum_of
from .stepper import RulesStepper, Stepper, TableStepper
from .tables import MAX_TABLE_STATES, n_states
from .types import Layout, LayoutSlots, State
from .world import DEFAULT_MAX_STEPS, World, compose_signature, world_of
from .world_state import world_state, world_state_size

RENDER_MODES = ("ansi", "rgb_array", "human")
__all__ = ["DEFAULT_MAX_STEPS", "ENV_SIGNATURE", "WarehouseEnv", "env", "parallel_env", "raw_env"]
#: What ``state()`` gives: the world (v2) or every robot's observation, concatenated (v1).
STATE_MODES = ("world", "observations")


class WarehouseEnv(ParallelEnv):
    """Piece collecting warehouse: robots collect pieces and bring them to the goal.

    PettingZoo ``warehouse_v0``, a ``ParallelEnv`` (``warehouse.env()`` gives its AEC form):
    the world of the master's thesis "Performing a piece collecting task with a Q-Learning
    agent"; the rules are stated in docs/RULES.md.

    Description
    -----------
    A grid of walls, floor, pieces and one goal, read from a map (``#`` wall, ``.`` floor,
    ``P`` piece, ``G`` goal, one ``S`` per robot). Robots ``robot_0 ... robot_{n-1}``,
    numbered row-major by their ``S`` cell, move at once, one action each per step. A robot
    that enters a piece's cell collects it; a robot that enters the goal delivers what it
    carries and finishes. The task: collect every piece and reach the goal in as few steps
    as possible (``warehouse.solve(map)`` gives the optimum). Pieces are shared by a fleet,
    and robots block each other (docs/RULES.md section 6).

    Action Space
    ------------
    ``Discrete(4)`` per robot, :class:`warehouse.Action`:

    | Num | Name  | Action               |
    |-----|-------|----------------------|
    | 0   | up    | move to row - 1      |
    | 1   | down  | move to row + 1      |
    | 2   | left  | move to column - 1   |
    | 3   | right | move to column + 1   |

    A move into a wall, off the grid or into another robot is refused: the robot stays, and
    the step counts. With ``collect="action"`` the space is ``Discrete(5)``: action 4,
    ``Action.COLLECT``, stays and picks up the piece on the robot's cell (the only way to
    collect; on a cell without a piece it costs the energy of a step).

    Observation
    -----------
    ``Box(0, 1, (D,), float32)`` per robot, these parts in this order:

    1. vision: the k x k window centred on the robot (``vision=k``), one row-major layer
       each for the walls (outside the grid counts as wall), the goal, the pieces still in
       the world and, in a fleet, the other robots on the grid;
    2. the pieces array (``pieces_array=True``): one entry per piece, in row-major order of
       the map: 0 in the world, 1 collected by this robot, 0.5 collected by another robot;
    3. the position (``position=True``): ``row / (M - 1)`` and ``col / (N - 1)``.

    Length ``D = L k^2 + n_pieces + 2``, ``L = 3`` layers for one robot and 4 for a fleet,
    less the parts switched off: 32 on ``simple_3``, 42 on ``fleet_3``. With ``layouts`` the
    pieces array has the source's largest piece count (0 in the slots a smaller layout lacks).

    ``observation="agnostic"`` gives instead a whole-map egocentric view: the same layers over
    ``(2 R - 1) x (2 C - 1)`` cells centred on the robot (``observation_max = (R, C, P)``,
    default ``(10, 10, 5)``), then the pieces the robot carries divided by P; its length
    ``L (2R - 1)(2C - 1) + 1`` (1,084 for one robot) is the same for every map that fits.
    ``state()`` is the world's state (docs/RULES.md section 6.5), float32 of length
    ``(3 + n) H W + P n`` in ``state_space``: the walls, goal and pieces layers over the
    ``H x W`` grid, one layer per robot on the grid, and which robot holds which of the P
    pieces (``state="observations"``: every robot's observation concatenated, v1's).
    Infos: ``position`` (int64 (2,)) and the ints ``carrying``, ``blocked``, ``bumped``,
    ``steps``.

    Rewards
    -------
    The thesis's Eq. 3.1, per robot and step: the energy cost -1 on every step, plus at most
    one of: +100 per carried piece on reaching the goal (``delivery``), +100 for collecting
    a piece (``piece``), -10 for a move refused by a wall or the border (``bump``), the bump
    cost for a move refused by another robot (``robot_block``). Every term can be changed:
    ``rewards={"bump": -5}``. With the defaults, a plan of L steps that collects all n
    pieces returns ``200 n - L``.

    Starting State
    --------------
    Every robot on its ``S`` cell, every piece in the world, step 0. A fixed map has no
    randomness: ``reset(seed=s)`` seeds the spaces' ``sample()``. With ``layouts`` or
    ``piece_motion`` it also seeds the env's stream (``numpy.random.default_rng(s)``), from
    which each reset draws the episode's layout and each step the pieces' moves; a reset
    without a seed goes on with the stream. Infos then add ``layout`` (the layout's name,
    which ``warehouse show`` loads; with ``layout_info=True``), ``level`` (its index in the
    split: generator seed ``level``, or ``2^30 + level`` on the test split; a list's
    position) and ``optimum`` (its exact optimum return, with ``layout_info=True``; the
    static map's when pieces move).

    Episode End
    -----------
    A robot is **terminated** when it enters the goal, and **truncated** when the step limit
    (``max_steps``, alias ``max_cycles``; 500) is reached before it does; reaching the goal
    on the last step is a termination. The episode ends when every robot is done or at the
    step limit; ``agents`` is then empty. Until then a finished robot does what
    ``finished`` says:

    - ``"leave"`` (the default): it reports its flag once, then leaves the grid and
      ``agents`` and is absent from the next steps' dicts.
    - ``"stay"``: it leaves the grid (it blocks no one, no one sees it) but stays in
      ``agents``; its actions are accepted and ignored, its reward is 0, its observation is
      a copy of the last one it had (taken at the goal), and it reports
      ``terminated = truncated = False`` until the step the episode ends. On that step every
      robot reports its outcome: terminated if it reached the goal during the episode,
      truncated if not. For consumers that need the same agents at every step (TorchRL's
      ``PettingZooWrapper`` with default arguments, SuperSuit; docs/ECOSYSTEM.md).

    With one robot the two are the same.

    Arguments
    ---------
    map: a bundled map name (below), a map file path or a :class:`Layout` (``"simple_3"``;
        not needed with ``layouts``).
    vision: the side k of the vision window, odd, or 0 for no vision (3).
    max_steps: the step limit; None for 500 (the thesis's) or ``max_cycles``.
    render_mode: ``"ansi"`` (text), ``"rgb_array"`` (a uint8 image), ``"human"`` (a
        matplotlib window; without matplotlib the ansi text, printed to stdout) or None.
    n_robots: the number of robots; None for the map's ``S`` count (extra robots start on
        the nearest free floor cells, :meth:`Layout.with_robots`).
    rewards: a :class:`Rewards` or a dict of some of its fields (``piece``, ``delivery``,
        ``bump``, ``energy``, ``robot_block``); None for the thesis's.
    pieces_array: include the pieces array in the observation (True).
    position: include the position in the observation (True).
    backend: ``"auto"``, ``"table"`` or ``"rules"``: ``"table"`` steps through lookups
        compiled from the rules (one robot: its whole state space, up to 65,536 states; a
        fleet: per-cell lookups and memoised blocking patterns and observations, any size),
        ``"rules"`` through :func:`warehouse.rules.step`; ``"auto"`` picks ``"table"``
        wherever it can. Both give identical transitions.
    finished: ``"leave"`` or ``"stay"``, what a robot that finished does (Episode End).
    max_cycles: PettingZoo's name of ``max_steps``; giving both with different values
        raises ``ValueError``.
    layouts: a layout source, drawn from at every reset: a generator spec
        (``"generated:5-7x5-7:p1-3:w0.2"``, optional ``:r2`` robots, ``:n100`` training
        levels; or the same as a dict), or maps (names, files, a folder, a list of them);
        docs/RULES.md section 10.1. None: the one ``map``.
    split: ``"train"``, ``"validation"`` or ``"test"``: the generator seeds a spec draws
        from (disjoint).
    observation: ``"thesis"`` (the default, above) or ``"agnostic"``.
    observation_max: the agnostic view's largest map and piece count, ``(rows, cols,
        pieces)`` or ``"10x10:p5"``; a larger map raises ``ValueError``.
    piece_motion: the probability p that each piece in the world steps to a random free
        neighbouring cell after every step (docs/RULES.md section 10.2); 0.
    collect: ``"step"`` (entering a piece's cell collects it, the thesis's) or ``"action"``
        (only COLLECT does; docs/RULES.md section 10.3).
    layout_info: put the episode's layout name (``"layout"``, a str, which ``warehouse show``
        loads) and its exact optimum (``"optimum"``, computed once per layout) in the infos;
        False (the default) leaves both out, so resets run no solver and consumers that take
        numbers only (TorchRL's ``PettingZooWrapper``) work as they are. ``env.optimum()``
        gives the optimum on request either way.
    state: what ``state()`` gives: ``"world"`` (the default, v2), the world's state
        (docs/RULES.md section 6.5), or ``"observations"`` (v1's), every robot's observation
        concatenated.
    capacity: the most pieces a robot carries; the goal becomes a drop-off (a loaded robot
        hands its pieces over and goes on; docs/RULES.md section 10.5). None (the default):
        unlimited, the thesis's rule.
    trail: with ``observation="agnostic"``, K > 0 adds a layer of the cells the robot left in
        its last K steps, the latest brightest (docs/RULES.md section 10.6; a policy that
        reads where it has just been); 0 (the default): none.
    world: a :class:`warehouse.World` (the world description, validated) instead of the
        world's arguments above (``map`` to ``collect``); the others (``render_mode``,
        ``backend``, ``layout_info``, ``state``) still apply.

    Registered Configurations
    -------------------------
    The bundled maps (``warehouse maps`` prints their optima, a fleet's team optimum):

    | map             | size  | pieces | robots | note                                  |
    |-----------------|-------|--------|--------|---------------------------------------|
    | simple_1        | 5x5   | 1      | 1      | thesis experiments 1-2                |
    | simple_3        | 5x5   | 3      | 1      | thesis experiments 3-4 (the default)  |
    | complex_2       | 7x7   | 2      | 1      | thesis experiments 5-6                |
    | complex_4       | 7x7   | 4      | 1      | thesis experiments 7-8                |
    | fleet_3         | 7x9   | 4      | 3      | a fleet                               |
    | fleet_4         | 10x10 | 6      | 4      | four robots, one goal in the middle   |
    | fleet_6         | 12x12 | 6      | 6      | six robots in a shelved store         |
    | fleet_8         | 16x16 | 8      | 8      | eight robots; a plan and a bound      |
    | fleet_corridor  | 4x13  | 2      | 2      | two robots, one must yield            |
    | fleet_split     | 5x13  | 4      | 2      | two robots, splitting the pieces pays |
    | warehouse_10x12 | 10x12 | 5      | 1      | a larger map                          |

    Gymnasium: ``gymnasium.make("warehouse/PieceCollect-v0", map=...)``, one robot, the same
    arguments, ``max_episode_steps`` 500.

    Version History
    ---------------
    - v2 (``warehouse_v2``; Gymnasium ``warehouse/PieceCollect-v2``): ``state()`` and
      ``state_space`` are the world's state (docs/RULES.md section 6.5); v1's, every
      robot's observation concatenated, is ``state="observations"``, the default of
      ``warehouse_v1`` and ``warehouse_v0``. Observations, rewards and dynamics are v1's.
    - v1 (``warehouse_v1``; Gymnasium ``warehouse/PieceCollect-v1``): the dynamic warehouse,
      thesis 6.2.2-6.2.3: ``layouts`` and ``split``, the agnostic observation, moving pieces,
      the collect action (``Action.COLLECT``). The defaults are v0's, transition for
      transition, so ``warehouse/PieceCollect-v0`` stays registered as the same class.
    - v0 (``warehouse_v0``; Gymnasium ``warehouse/PieceCollect-v0``): the initial version.

    Any change to the observations, the rewards or the dynamics for the same arguments bumps
    the version (``warehouse_v2``, ``PieceCollect-v2``); a new option whose default keeps
    the old behaviour does not.
    """

    metadata = {
        "name": "warehouse_v2",
        "render_modes": list(RENDER_MODES),
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # The signature is ENV_SIGNATURE (set below): the world's arguments (World.of) and
        # the adapter's own, composed once.
        bound = ENV_SIGNATURE.bind(None, *args, **kwargs).arguments
        own = {name: bound.get(name, ENV_OWN[name].default) for name in ENV_OWN}
        world = world_of(bound, own.pop("world"))
        self._setup(world, **own)

    def _setup(
        self, world: World, render_mode: str | None, backend: str, layout_info: bool, state: str
    ) -> None:
        if state not in STATE_MODES:
            raise ValueError(f"state must be 'world' or 'observations', got {state!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        #: The world description this env plays (:class:`warehouse.World`).
        self.world = world
        self.state_mode = state
        self.collect = world.collect
        self.layout_info = bool(layout_info)
        self.piece_motion = world.piece_motion
        self.split = world.split
        self.obs_config = world.observation
        self.source: LayoutSource | None = world.source
        self.layout = layout = world.layout
        self._max_steps = world.max_steps
        self.rewards = world.rewards
        self._n_actions = world.n_actions
        self._rng = np.random.default_rng()
        self.render_mode = render_mode
        self.finished = finished = world.finished
        self.possible_agents = [f"robot_{i}" for i in range(world.n_robots)]
        #: The robots this episode's layout has (its first ones; a level of a source with
        #: a robot range may leave the others absent, docs/RULES.md section 10.7).
        self._present = self.possible_agents[: layout.n_robots]
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        self._no_actions = [0] * len(self.possible_agents)  # copied for each step's actions
        self.agents: list[str] = []
        self._live: list[str] = []  # the robots on the grid; ``agents`` with "leave"
        #: Piece slots of every episode's state (the source's largest piece count).
        self._piece_slots = world.max_pieces
        size = world.observation_size
        # One space object per robot, returned on every call.
        self.observation_spaces = {
            a: spaces.Box(0.0, 1.0, (size,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(self._n_actions) for a in self.possible_agents}
        #: The grid :meth:`state` covers: the map's, or the source's largest.
        self._state_shape = world.max_shape
        if state == "world":
            state_size = world_state_size(*self._state_shape, world.n_robots, self._piece_slots)
        else:
            state_size = world.n_robots * size
        #: What :meth:`state` returns, for every episode (docs/RULES.md section 6.5).
        self.state_space = spaces.Box(0.0, 1.0, (state_size,), np.float32)
        self.backend = _choose_backend(backend, layout, self._table_refusal())
        self._moving = world.moving
        #: One robot, "leave", one fixed layout, no moving pieces, no window: :meth:`step`'s
        #: shortcut applies (everything else takes its general path, which gives the same).
        self._solo = (
            world.n_robots == 1
            and finished == "leave"
            and self.source is None
            and not self._moving
            and not self.layout_info
            and render_mode != "human"
        )
        #: Whether infos carry the layout's level (a source) or name and optimum.
        self._tagged = self.source is not None or self.layout_info
        self._slot_stepper: RulesStepper | None = None  # with a source: its one slot
        self._world: Stepper = self._make_world()
        self._started = False
        self._warned_cut = False  # see _warn_cut_episode
        self._left_last_step = False
        self._pending_snapshot: dict | None = None
        self._viewer = None
        self._last_obs: list[np.ndarray | None] = [None] * world.n_robots
        self._level = 0
        self._episode_optimum: float | None = None  # computed on request

    def _make_world(self) -> Stepper:
        """The stepper of this episode's world (B = 1): the compiled tables for one robot,
        the fleet lookups for a fleet, or the rules (``backend="rules"`` and the dynamic
        options)."""
        if self.backend == "rules" and self.source is not None:
            # one slot, given each episode's layout: the rules' lookups are rewritten in
            # place, not rebuilt (LayoutSlots)
            if self._slot_stepper is None:
                slots = LayoutSlots(
                    [self.layout], self._state_shape, self._piece_slots, self.world.n_robots
                )
                self._slot_stepper = RulesStepper(
                    slots, 1, self.rewards, self.obs_config, self.max_steps, self.collect,
                    self.piece_motion, self._piece_slots, self.world.capacity,
                )  # fmt: skip
            self._slot_stepper.layouts.put(0, self.layout)
            self._slot_stepper.reset()
            return self._slot_stepper
        if self.backend == "rules":
            return RulesStepper(
                self.layout, 1, self.rewards, self.obs_config, self.max_steps, self.collect,
                self.piece_motion, self._piece_slots, self.world.capacity,
            )  # fmt: skip
        if self.layout.n_robots == 1:
            return TableStepper(
                [(self.layout, self.obs_config)], self.rewards, self.max_steps, self.collect
            )
        return FleetStepper(
            fleet_tables(self.layout, self.rewards, self.obs_config), self.max_steps
        )

    def optimum(self, layout: Layout | None = None) -> float:
        """The exact optimum return of ``layout`` (this episode's when None) under the env's
        rewards and collect mode: one robot's best return, a fleet's team optimum; NaN
        where the solver cannot answer. With moving pieces it is the static map's. Computed
        on request (and cached per layout), never on reset."""
        if layout is not None and layout is not self.layout:
            return optimum_of(self.world, layout)
        if self._episode_optimum is None:
            self._episode_optimum = optimum_of(self.world, self.layout)
        return self._episode_optimum

    @property
    def max_steps(self) -> int:
        """The step limit (truncation); setting it takes effect at once."""
        return self._max_steps

    @max_steps.setter
    def max_steps(self, value: int) -> None:
        self._max_steps = value
        self.world = dataclasses.replace(self.world, max_steps=value)
        if "_world" in self.__dict__:
            self._world.max_steps = value

    @property
    def max_cycles(self) -> int:
        """PettingZoo's name of :attr:`max_steps` (setting one sets the other)."""
        return self.max_steps

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.max_steps = _positive_int("max_cycles", value)

    def _table_refusal(self) -> str | None:
        """Why the options rule out the table backend, or None when it serves them."""
        if self.source is not None:
            return "a new layout every episode (layouts=)"
        if self.piece_motion > 0:
            return "moving pieces (piece_motion > 0)"
        if self.layout.n_robots > 1 and self.collect == "action":
            return "a fleet with the collect action"
        if self.layout.n_robots > 1 and self.obs_config.agnostic:
            return "a fleet with the agnostic observation"
        if self.world.capacity is not None:
            return "a robot capacity (capacity=)"
        if self.obs_config.trail:
            return "a trail layer (trail=)"
        return None

    # -- PettingZoo API ---------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options={"snapshot": s}`` (or a pending
        :meth:`restore_on_next_reset`) continues the episode captured by :meth:`snapshot`."""
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(seed + i)
                self.observation_spaces[agent].seed(seed + i)
            self._rng = np.random.default_rng(seed)  # layout draws and moving pieces
        snapshot = (options or {}).get("snapshot") or self._pending_snapshot
        if snapshot is not None and any(snapshot["active"]):
            return self._restore(snapshot)
        self._warn_cut_episode()
        self._left_last_step = False
        if self.source is not None:  # one level from the stream
            self._level, self.layout = self.world.draw(self._rng)
            self._episode_optimum = None
        n = len(self.possible_agents)
        self._blocked = [False] * n  # per robot, the last step it took
        self._bumped = [False] * n
        self._returns = [0.0] * n
        if self.source is not None:  # the level's robots (a robot range leaves some absent)
            self._present = self.possible_agents[: self.layout.n_robots]
        self.agents = list(self._present)
        self._live = self.agents if self.finished == "leave" else list(self._present)
        self._last_obs = [None] * n
        if self.source is not None:  # a new layout, put into the stepper's slot
            self._world = self._make_world()
        else:
            self._world.reset()
        self._started = True
        observations = self._observations(self.agents)
        infos = {agent: self._info(i) for i, agent in enumerate(self.agents)}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def _warn_cut_episode(self) -> None:
        """Warn once per env when a fleet episode is reset right after the step in which
        some robots left while others are still on the grid (``finished="leave"``): the sign
        of a wrapper that ends the episode when the first robot is done, as TorchRL's
        ``PettingZooWrapper`` does with its default ``done_on_any`` (docs/ECOSYSTEM.md)."""
        n = len(self._present)
        if self._left_last_step and 0 < len(self.agents) < n and not self._warned_cut:
            self._warned_cut = True
            warnings.warn(
                f"reset() while {len(self.agents)} of {n} robots are still on the grid and "
                "the others have left: a wrapper that ends an episode when the first robot "
                "is done cuts fleet episodes short (TorchRL's PettingZooWrapper: pass "
                "use_mask=True, done_on_any=False, or make the env with finished='stay'; "
                "docs/ECOSYSTEM.md)",
                stacklevel=2,
            )

    def snapshot(self) -> dict[str, Any]:
        """The episode in progress as plain data (lists and numbers), e.g. for a checkpoint."""
        if not self._started:
            raise RuntimeError("call reset() first")
        state = self._current_state()
        snapshot = {
            "positions": state.positions[0].tolist(),
            "owner": state.owner[0].tolist(),
            "active": state.active[0].tolist(),
            "steps": int(state.steps[0]),
            "blocked": [bool(b) for b in self._blocked],
            "bumped": [bool(b) for b in self._bumped],
            "returns": [float(r) for r in self._returns],
        }
        if self.source is not None or self.piece_motion > 0:  # what a fixed map keeps implicit
            snapshot["layout"] = self.layout.name
            snapshot["level"] = getattr(self, "_level", 0)
            snapshot["pieces"] = state.pieces[0].tolist()
            snapshot["rng"] = self._rng.bit_generator.state
        if state.trail is not None:
            snapshot["trail"] = state.trail[0].tolist()
        if self.finished == "stay":  # what the robots waiting at the goal keep reporting
            snapshot["last_observations"] = [
                None if obs is None else obs.tolist() for obs in self._last_obs
            ]
        return snapshot

    def restore_on_next_reset(self, snapshot: dict[str, Any]) -> None:
        """Make ``reset()`` continue ``snapshot`` instead of starting afresh, until the next
        ``step()`` (for callers such as TorchRL collectors, which reset without options and
        may reset more than once before stepping). ``None`` makes the next ``reset()`` start
        afresh, deliberately leaving any episode in progress (a trainer's greedy episode
        after training): no warning that a wrapper cut it short."""
        self._pending_snapshot = snapshot
        if snapshot is None:
            self._left_last_step = False

    def _restore(self, snap: dict[str, Any]):
        if "layout" in snap:
            self._level = int(snap.get("level", 0))
            # the level of this env's source (a map of a list may carry another robot count
            # than its file's), else the named map
            level = self.world.level(self._level) if self._level < self.world.levels_in() else None
            same = level is not None and level.name == snap["layout"]
            self.layout = level if same else load_map(snap["layout"])
            self._rng.bit_generator.state = snap["rng"]
            self._episode_optimum = None
        n = len(self.possible_agents)
        self._present = self.possible_agents[: self.layout.n_robots]
        width = len(snap["owner"])
        state = State(
            positions=np.array([snap["positions"]], dtype=np.int64).reshape(1, n, 2),
            owner=np.array([snap["owner"]], dtype=np.int64).reshape(1, width),
            active=np.array([snap["active"]], dtype=bool).reshape(1, n),
            steps=np.array([snap["steps"]], dtype=np.int64),
        )
        if "pieces" in snap:
            state.pieces = np.array([snap["pieces"]], dtype=np.int64).reshape(1, width, 2)
        if self.obs_config.trail:
            state.trail = np.array([snap["trail"]], dtype=np.int64).reshape(
                1, n, self.obs_config.trail, 2
            )
        self._blocked = [bool(b) for b in snap["blocked"]]
        self._bumped = [bool(b) for b in snap["bumped"]]
        self._returns = [float(r) for r in snap["returns"]]
        self.agents = [a for i, a in enumerate(self.possible_agents) if state.active[0, i]]
        self._live = self.agents
        if self.finished == "stay":
            self.agents = list(self._present)
            self._last_obs = [
                None if obs is None else np.array(obs, dtype=np.float32)
                for obs in snap.get("last_observations", [None] * n)
            ]
        self._started = True
        self._world = self._make_world()
        self._world.set_state(state)
        observations = self._observations(self.agents)
        for agent, last in zip(self.possible_agents, self._last_obs):
            if last is not None and agent in observations:  # waiting ("stay")
                observations[agent] = last.copy()
        infos = {agent: self._info(self._index[agent]) for agent in self.agents}
        return observations, infos

    def step(self, actions: dict[str, Any]):
        """One step of every robot on the grid; ``actions`` maps each to an int action.

        One path for every stepper: check the actions, :meth:`Stepper.step_one`, then the
        dicts (this is the hot path: one loop, no comprehensions)."""
        self._pending_snapshot = None
        if not self.agents:
            if not self._started:
                raise RuntimeError("call reset() before step()")
            raise RuntimeError("the episode is over; call reset() before step()")
        if self._solo and actions.__class__ is dict and len(actions) == 1:
            # the shortcut (see ``_solo``): the general path's step, its dicts written out
            agent = self._live[0]
            action = actions.get(agent, actions)  # ``actions`` itself: the robot's key is missing
            if action is not actions:
                if action.__class__ is not int or not 0 <= action < self._n_actions:
                    action = _action_value(agent, action, self._n_actions)
                reward, terminated, truncated, self._blocked[0], self._bumped[0], obs, info = (
                    self._world.step_solo(action)
                )
                self._returns[0] += reward
                if terminated or truncated:
                    self.agents = self._live = []
                return (
                    {agent: obs},
                    {agent: reward},
                    {agent: terminated},
                    {agent: truncated},
                    {agent: info},
                )
        live, index, n_act = self._live, self._index, self._n_actions
        chosen = self._no_actions[:]
        try:  # a dict of plain ints for exactly the live robots passes at once
            if actions.__class__ is not dict or len(actions) != len(live):
                raise KeyError
            for agent in live:
                action = actions[agent]
                if action.__class__ is not int or not 0 <= action < n_act:
                    action = _action_value(agent, action, n_act)
                chosen[index[agent]] = action
        except KeyError:  # finished robots' names, a missing robot, not a dict: the full check
            chosen = _check_actions(actions, index, live, n_act).tolist()
        world = self._world
        results = world.step_one(chosen, world.motion_draws(self._rng) if self._moving else None)
        blocked, bumped, returns = self._blocked, self._bumped, self._returns
        if self.finished == "stay":
            rewards, reached = [0.0] * len(index), [False] * len(index)
            for agent in live:
                i = index[agent]
                rewards[i], reached[i], _, blocked[i], bumped[i] = results[i][:5]
                returns[i] += rewards[i]
            self._live = [a for a in live if not (reached[index[a]] or results[index[a]][2])]
            result = self._report_all(rewards, reached)
        else:
            observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
            ended = False
            for agent in live:
                i = index[agent]
                reward, terminated, truncated, blocked[i], bumped[i], obs, info = results[i]
                returns[i] += reward
                observations[agent], rewards[agent], infos[agent] = obs, reward, info
                terminations[agent], truncations[agent] = terminated, truncated
                if terminated or truncated:
                    ended = True
            if self._tagged:
                for info in infos.values():
                    self._add_layout_info(info)
            if ended:  # the robots that finished leave (most steps: nobody)
                self.agents = self._live = [
                    a for a in live if not (terminations[a] or truncations[a])
                ]
            self._left_last_step = ended and bool(self.agents)
            result = observations, rewards, terminations, truncations, infos
        if self.render_mode == "human":
            self.render()
        return result

    def _report_all(self, reward: list[float], terminated: list[bool]):
        """``finished="stay"``: the step's dicts for every robot, from this step's per-robot
        ``reward`` and ``terminated``. The rules have already made the finished robots
        inactive (off the grid, reward 0); here they keep their last observation, and the
        flags wait for the end of the episode."""
        observations = self._observations(self.agents)
        ended = not self._live
        rewards, terminations, truncations, infos = {}, {}, {}, {}
        for agent in self.agents:
            i = self._index[agent]
            if terminated[i]:  # reached the goal this step: the view it keeps
                self._last_obs[i] = observations[agent].copy()
            elif self._last_obs[i] is not None:
                observations[agent] = self._last_obs[i].copy()
            rewards[agent] = float(reward[i])
            reached = self._last_obs[i] is not None
            terminations[agent] = ended and reached
            truncations[agent] = ended and not reached
            infos[agent] = self._info(i)
        if ended:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observations(self, agents: list[str]) -> dict[str, np.ndarray]:
        rows = self._world.observe_one([self._index[agent] for agent in agents])
        return dict(zip(agents, rows))

    def _info(self, i: int) -> dict[str, Any]:
        info = self._world.info_one(i, self._blocked[i], self._bumped[i])
        if self._tagged:
            self._add_layout_info(info)
        return info

    def _add_layout_info(self, info: dict[str, Any]) -> None:
        """With a layout source, which level this episode plays; with ``layout_info=True``
        also the layout's name and exact optimum (computed on request, cached per layout)."""
        info["level"] = self._level
        if self.layout_info:
            info["layout"], info["optimum"] = self.layout.name, self.optimum()

    def _current_state(self) -> State:
        return self._world.state

    # -- state access and rendering ---------------------------------------------------------

    @property
    def state_arrays(self) -> State:
        """A copy of the current world state (batch of one)."""
        if not self._started:
            raise RuntimeError("call reset() first")
        return self._current_state().copy()

    @property
    def episode_returns(self) -> dict[str, float]:
        """Undiscounted return of each robot so far in this episode."""
        return {a: float(self._returns[i]) for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        """A global view for centralised critics, in :attr:`state_space`: with
        ``state="world"`` (the default) the world itself, float32 ``(3 + n) H W + P n``: the
        walls, goal and pieces layers, one layer per robot on the grid and who holds which
        piece (:func:`warehouse.world_state.world_state`, docs/RULES.md section 6.5; H x W
        the map's size, with ``layouts`` the source's largest). With
        ``state="observations"`` (v1's) every robot's observation as the rules compute it
        now, also for robots that finished, concatenated."""
        if self.state_mode == "observations":
            return self._world.observe()[0].reshape(-1)
        return world_state(
            self.layout, self._current_state(), self._state_shape, self._piece_slots
        )[0]

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from . import render

        if not self._started:
            raise RuntimeError("call reset() before render()")
        state = self._current_state()
        if self.render_mode == "ansi":
            return render.to_ansi(self.layout, state)
        if self.render_mode == "rgb_array":
            return render.to_rgb(self.layout, state)
        if self._viewer is None:
            self._viewer = render.open_window(self.metadata["name"], self.metadata["render_fps"])
        self._viewer.show(self.layout, state)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _check_actions(actions: Any, index: dict[str, int], live: list[str], n: int = 4) -> np.ndarray:
    """Validate an action dict; returns (n_robots,) int64 with 0 for robots not acting."""
    if not isinstance(actions, dict):
        raise ValueError(
            f"actions must be a dict from robot name to action, got {type(actions).__name__}"
        )
    chosen = np.zeros(len(index), dtype=np.int64)
    for agent in actions:
        if agent not in index:
            raise ValueError(f"unknown robot {agent!r} (robots: {', '.join(index)})")
    for agent in live:  # robots that already finished are not looked at
        if agent not in actions:
            raise ValueError(f"no action for {agent}; every live robot needs one")
        chosen[index[agent]] = _action_value(agent, actions[agent], n)
    return chosen


def _action_value(agent: str, action: Any, n: int = 4) -> int:
    """``action`` as a plain int in ``0..n-1``: ints, :class:`Action` members, numpy
    integers and 0-d integer arrays are accepted; bools, floats and the rest raise."""
    if type(action) is int and 0 <= action < n:
        return action
    try:
        if isinstance(action, (bool, np.bool_)) or np.ndim(action) != 0:
            raise TypeError
        value = operator.index(action.item() if isinstance(action, np.ndarray) else action)
    except TypeError:
        raise ValueError(
            f"invalid action {action!r} for {agent}: expected an integer 0..{n - 1}"
        ) from None
    if not 0 <= value < n:
        raise ValueError(f"invalid action {action!r} for {agent}: expected an integer 0..{n - 1}")
    return value


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _choose_backend(backend: str, layout: Layout, refusal: str | None = None) -> str:
    """One robot steps through tables of its whole state space (at most MAX_TABLE_STATES);
    a fleet through per-cell lookups and memoised patterns, which have no size limit. The
    dynamic options (``refusal`` says which) step through the rules."""
    if backend not in ("auto", "table", "rules"):
        raise ValueError(f"backend must be 'auto', 'table' or 'rules', got {backend!r}")
    if refusal is not None:
        if backend == "table":
            raise ValueError(f"backend 'table' does not serve {refusal}; use 'rules' or 'auto'")
        return "rules"
    small = layout.n_robots > 1 or n_states(layout) <= MAX_TABLE_STATES
    if backend == "auto":
        return "table" if small else "rules"
    if backend == "table" and not small:
        raise ValueError(
            f"backend 'table' needs at most {MAX_TABLE_STATES} states for one robot; "
            f"map {layout.name!r} has {n_states(layout)} states"
        )
    if backend not in ("table", "rules"):
        raise ValueError(f"backend must be 'auto', 'table' or 'rules', got {backend!r}")
    return backend


def _shares_the_env_doc(factory):
    """Append :class:`WarehouseEnv`'s documentation to ``factory``'s one-line docstring."""
    if factory.__doc__ and WarehouseEnv.__doc__:
        body = inspect.cleandoc(WarehouseEnv.__doc__).split("\n", 1)[1]
        factory.__doc__ = inspect.cleandoc(factory.__doc__) + "\n" + body
    return factory


#: The PettingZoo adapter's own arguments, beside the world's (:data:`WORLD_ARGUMENTS`).
ENV_OWN: dict[str, inspect.Parameter] = {
    name: inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=kind)
    for name, default, kind in (
        ("render_mode", None, "str | None"),
        ("backend", "auto", "str"),
        ("layout_info", False, "bool"),
        ("state", "world", "str"),
        ("world", None, "World | None"),
    )
}
#: The env's arguments in their order (positional callers keep working): the one signature
#: of :class:`WarehouseEnv`, :func:`parallel_env`, :func:`raw_env` and :func:`env`.
ENV_SIGNATURE = compose_signature(
    [inspect.Parameter("self", inspect.Parameter.POSITIONAL_ONLY)],
    [
        "map",
        "vision",
        "max_steps",
        "render_mode",
        "n_robots",
        "rewards",
        "pieces_array",
        "position",
        "backend",
        "finished",
        "max_cycles",
        "layouts",
        "split",
        "observation",
        "observation_max",
        "piece_motion",
        "collect",
        "layout_info",
        "state",
        "capacity",
        "trail",
        "world",
    ],  # fmt: skip
    ENV_OWN,
)
WarehouseEnv.__init__.__signature__ = ENV_SIGNATURE  # type: ignore[attr-defined]


def _factory(function, returns: str):
    """``function`` with the env's one signature, returning ``returns``, and the env's
    documentation after its own first line (PettingZoo's ``parallel_wrapper_fn`` pattern)."""
    parameters = list(ENV_SIGNATURE.parameters.values())[1:]
    function.__signature__ = inspect.Signature(parameters, return_annotation=returns)
    return _shares_the_env_doc(function)


def parallel_env(*args: Any, **kwargs: Any) -> WarehouseEnv:
    """The warehouse under PettingZoo's Parallel API: a :class:`WarehouseEnv`."""
    return WarehouseEnv(*args, **kwargs)


def raw_env(*args: Any, **kwargs: Any) -> WarehouseEnv:
    """The unwrapped env, PettingZoo's ``raw_env``: the :class:`WarehouseEnv` (a
    ``ParallelEnv``) that :func:`parallel_env` returns too, as this env has no wrappers."""
    return WarehouseEnv(*args, **kwargs)


def env(*args: Any, **kwargs: Any) -> AECEnv:
    """The warehouse under PettingZoo's AEC API: ``parallel_to_aec`` of the
    :class:`WarehouseEnv` (robots act in turn, the world steps after the last one)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(WarehouseEnv(*args, **kwargs))


parallel_env = _factory(parallel_env, "WarehouseEnv")
raw_env = _factory(raw_env, "WarehouseEnv")
env = _factory(env, "AECEnv")
