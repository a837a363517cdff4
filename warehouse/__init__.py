"""warehouse: the piece-collecting warehouse of the Q-learning thesis, for reinforcement learning.

    >>> import warehouse
    >>> env = warehouse.parallel_env(map="simple_3", vision=3)   # PettingZoo ParallelEnv
    >>> aec = warehouse.env(map="fleet_3", finished="stay")      # PettingZoo AEC
    >>> warehouse.solve("simple_3").total_return                 # exact optimum
    584.0

Layers, bottom up (docs/DESIGN.md): :mod:`warehouse.types`, :mod:`warehouse.text` and
:mod:`warehouse.maps` (data), :mod:`warehouse.world` (the world description),
:mod:`warehouse.rules` (pure batched rules, a layout per world), :mod:`warehouse.tables` and
:mod:`warehouse.fleet_tables` (the rules compiled), :mod:`warehouse.stepper` (one stepper
protocol over B worlds), :mod:`warehouse.values`, :mod:`warehouse.solver`,
:mod:`warehouse.fleet_solver`, :mod:`warehouse.ceiling` (optima), :mod:`warehouse.generator`
and :mod:`warehouse.layouts` (layout sources), then the adapters: :mod:`warehouse.env`
(PettingZoo), :mod:`warehouse.vector` (Gymnasium vector env), :mod:`warehouse.gym_env`
(Gymnasium, one robot), and :mod:`warehouse.render` (optional).
No module here imports torch.
"""

from importlib import metadata as _metadata

from . import _loading as _loading  # first: a Ctrl-C while `python -m warehouse` loads
from . import warehouse_v0, warehouse_v1, warehouse_v2
from .ceiling import Ceiling, gamma_ceiling
from .env import WarehouseEnv, env, parallel_env, raw_env
from .episodes import Episode, run_episode, run_episodes
from .fleet_ceiling import FleetCeiling
from .fleet_solver import FleetSolution
from .generator import GeneratorError, generate_map
from .gym_env import ENV_ID, PieceCollectEnv, register
from .layouts import LayoutSourceError, layout_source
from .maps import MapError, bundled_maps, format_layout, load_map, parse_map
from .solver import Solution, SolverError, TaskResult, classify, classify_episode, solve
from .stores import generate_store
from .tables import compile_observations, compile_transitions
from .types import (
    ACTION_NAMES,
    COLLECT,
    COLLECT_MODES,
    DOWN,
    LEFT,
    N_ACTIONS,
    RIGHT,
    UP,
    Action,
    Layout,
    LayoutSet,
    ObservationConfig,
    Rewards,
    State,
    n_actions,
)
from .vector import WarehouseVectorEnv, vector_env
from .world import World

try:  # one version, written in pyproject.toml
    __version__ = _metadata.version("warehouse-rl")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

register()

__all__ = [
    "ACTION_NAMES",
    "COLLECT",
    "COLLECT_MODES",
    "DOWN",
    "ENV_ID",
    "LEFT",
    "N_ACTIONS",
    "RIGHT",
    "UP",
    "Action",
    "Ceiling",
    "FleetCeiling",
    "FleetSolution",
    "GeneratorError",
    "Layout",
    "LayoutSet",
    "LayoutSourceError",
    "MapError",
    "ObservationConfig",
    "PieceCollectEnv",
    "Rewards",
    "Solution",
    "SolverError",
    "State",
    "TaskResult",
    "WarehouseEnv",
    "WarehouseVectorEnv",
    "World",
    "bundled_maps",
    "classify",
    "classify_episode",
    "Episode",
    "run_episode",
    "run_episodes",
    "compile_observations",
    "compile_transitions",
    "env",
    "format_layout",
    "gamma_ceiling",
    "generate_map",
    "generate_store",
    "layout_source",
    "load_map",
    "n_actions",
    "parallel_env",
    "parse_map",
    "raw_env",
    "register",
    "solve",
    "vector_env",
    "warehouse_v0",
    "warehouse_v1",
    "warehouse_v2",
]
