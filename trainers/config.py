"""The typed training configuration: defaults are the thesis's (docs/RULES.md, "The agent").

Every field has a docstring; the command line and TOML files are built from these fields, and
``validate`` rejects bad values before any work starts, naming the field and the allowed range.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .presets import expand_preset, preset_fields, without_unread

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

AGENTS = ("dqn", "vdn", "qmix", "tabular", "ippo", "mappo", "supervised")
#: How pieces are collected (warehouse.COLLECT_MODES; the world package is not imported here).
COLLECT_MODES = ("step", "action")
#: The learners on the Q-network: independent robots sharing it ("dqn"), or a team value mixed
#: from the robots' values by TorchRL's VDNMixer ("vdn") or QMixer ("qmix").
NETWORK_AGENTS = ("dqn", "vdn", "qmix")
#: The actor-critics on TorchRL's ClipPPOLoss (trainers/actor_critic.py): a policy shared by
#: the robots, with each robot's own critic ("ippo") or one critic of the team's state ("mappo").
PPO_AGENTS = ("ippo", "mappo")
#: The fields of other readers ("network", "all") that the PPO agents read too; every other
#: field of theirs is refused unless at its default.
PPO_READS = frozenset(
    {
        "agent", "map", "vision", "n_robots", "collect", "capacity", "max_steps", "episodes",
        "seed",
        "gamma", "out", "checkpoint_every", "tensorboard", "quiet", "plot", "observation",
        "observation_max", "pieces_array", "position", "hidden", "hidden_layers",
        "activation", "lr", "batch_size", "frames_per_batch", "agent_id", "envs", "engine",
        "layouts", "piece_motion", "network", "conv_channels", "dueling", "curriculum",
        "plr_replay", "plr_staleness", "plr_temperature", "plr_score", "plr_robust", "trail",
    }
)  # fmt: skip
#: The fields of other readers that the supervised learner (``agent = "supervised"``, the
#: representation ceiling: trainers/engines/supervised.py) reads; every other field of theirs
#: is refused unless at its default.
SUPERVISED_READS = frozenset(
    {
        "agent", "layouts", "update_every", "observation", "observation_max",
        "vision", "pieces_array", "position", "collect", "max_steps", "episodes", "seed",
        "hidden", "hidden_layers", "activation", "network", "conv_channels", "dueling", "lr",
        "gamma", "buffer_size", "batch_size", "updates_per_step", "out", "checkpoint_every",
        "tensorboard", "quiet", "plot",
    }
)  # fmt: skip
#: The fields of the network agents that the Q-table reads too (its worlds: ``envs``).
TABULAR_READS = frozenset({"envs"})
SUPERVISED_LOSSES = ("values", "actions")
#: How a layout run picks each episode's level: "uniform" (LevelDraws) or "plr" (Robust
#: Prioritised Level Replay: trainers/engines/curriculum.py).
CURRICULA = ("uniform", "plr")
PLR_SCORES = ("value_loss", "learnability")
ENGINES = ("pettingzoo", "batched")
OBSERVATIONS = ("thesis", "agnostic")
ACTIVATIONS = ("sigmoid", "relu")
NETWORKS = ("mlp", "cnn")
TARGETS = ("none", "hard", "soft")
TABULAR_INITS = ("optimistic", "zero")
MIXING_STATES = ("compact", "observations", "world")
#: Fields whose default changed after runs were saved without them: the value that
#: reproduces how those runs trained, and the agents it applies to (a saved config of such an
#: agent without the field gets that value, not the current default).
FORMER_DEFAULTS: dict[str, tuple[Any, tuple[str, ...]]] = {
    "mixing_state": ("observations", ("qmix",))
}


def _role(default: Any, role: str, readers: str = "all") -> Any:
    """A TrainConfig field with ``default`` and its role and readers as metadata (``ROLES``,
    ``READERS``): the one place each field's part is written."""
    return dataclasses.field(default=default, metadata={"role": role, "readers": readers})


@dataclass(frozen=True)
class WorldSettings:
    """The world a run trains in (:data:`WORLD_FIELDS`): a config file's ``[world]`` table,
    ``TrainConfig.world``. Plain values, validated with the rest by
    :meth:`TrainConfig.validate`; ``trainers/worlds.py`` turns them into a
    :class:`warehouse.World`."""

    map: str = _role("simple_3", "experiment")
    """Bundled map name or map file path (not used with ``layouts``)."""
    layouts: str | None = _role(None, "experiment", "network")
    """Train on many maps instead of ``map``: a layout source, each episode playing a layout
    drawn from its training split. A generator spec (``"generated:5-7x5-7:p1-4:w0.2"``; with
    ``:nK`` the K training levels 0 to K-1, drawn at random; without, a new level every
    episode) or map names, files or folders separated by commas. One learner learns from
    ``envs`` worlds stepping together through the batched env (``engine`` is not read);
    ``warehouse evaluate RUN --layouts SOURCE --split test`` grades it on held-out layouts."""
    observation: str = _role("thesis", "learning", "network")
    """"thesis" (vision window, pieces array, position: tied to one map) or "agnostic" (a
    whole-map egocentric view and the pieces carried, the same length on every map up to
    ``observation_max``; docs/RULES.md section 3.1)."""
    observation_max: str = _role("10x10:p5", "learning", "network")
    """The agnostic observation's largest map and piece count, ``ROWSxCOLS:pPIECES``."""
    piece_motion: float = _role(0.0, "learning", "network")
    """Probability that each uncollected piece steps to a free neighbouring cell after every
    step (thesis 6.2.2; ``layouts`` runs, which may name a single map)."""
    vision: int = _role(3, "experiment")
    """Side k of the vision window (odd), or 0 for no vision."""
    n_robots: int | None = _role(None, "world")
    """Number of robots; None takes the map's S count. Robots share one network."""
    pieces_array: bool = _role(True, "learning", "network")
    """Include the collected-pieces array in the observation."""
    position: bool = _role(True, "learning", "network")
    """Include the normalised position in the observation."""
    collect: str = _role("step", "learning")
    """How pieces are collected: "step" (entering a piece's cell, the thesis) or "action" (only
    the fifth action, COLLECT, does: thesis 6.2.3; the network's output layer has 5 units)."""
    capacity: int | None = _role(None, "learning")
    """The most pieces a robot carries (pickup and delivery: the goal is a drop-off,
    docs/RULES.md section 10.5); None: unlimited, the thesis's rule. One map, not the
    tabular agent."""
    max_steps: int = _role(500, "learning")
    """Step limit of an episode (truncation)."""
    trail: int = _role(0, "learning", "network")
    """K > 0: the agnostic observation gains a layer of the cells the robot left in its last
    K steps, the latest brightest (docs/RULES.md section 10.6: a policy that reads where it
    has just been, against greedy loops); the network agents and the actor-critics. 0: none."""


@dataclass(init=False)
class TrainConfig:
    """Everything that decides a training run: the world (``world``, a
    :class:`WorldSettings`) and the learner's and run's fields.

    Built from keyword arguments, the world's fields among them, flat as a config file or
    the command line names them (``TrainConfig(map="simple_1", episodes=20)``), or with
    ``world=WorldSettings(...)``; each world field reads through, ``config.map`` being
    ``config.world.map``."""

    agent: str = _role("dqn", "experiment")
    """Learner: "dqn" (the thesis's MLP on TorchRL; in a fleet, independent robots sharing
    it), "vdn" / "qmix" (fleets: the team return through TorchRL's QMixerLoss with a VDNMixer
    or a QMixer over the same MLP), "tabular" (Q-table baseline, one robot), or "ippo" /
    "mappo" (TorchRL's ClipPPOLoss with a policy the robots share and each robot's own
    critic, or, fleets only, one critic of the team's state: trainers/actor_critic.py), or
    "supervised" (``layouts`` only: the Q-network trained on each level's exact optimal
    values, the representation ceiling: trainers/engines/supervised.py)."""
    engine: str = _role("pettingzoo", "run", "network")
    """How the DQN or actor-critic steps: "pettingzoo" (the env through TorchRL's
    PettingZooWrapper) or "batched" (the batched env: the compiled tables for one robot, the
    batched rules for a fleet). Both give exactly the same run; an actor-critic with envs
    above 1 steps the batched env."""
    world: WorldSettings = dataclasses.field(default_factory=WorldSettings)
    """The world: map or layout source, robots, observation, collect rule, capacity, step
    limit, pieces' motion (:class:`WorldSettings`; its fields read through)."""
    envs: int = _role(1, "learning", "network")
    """Worlds stepping together for the one learner of a run, each with its own episode:
    with ``layouts`` each its own layout; on one map E copies of the map in the batched env
    (a Q-learner through the many-maps engine, ``update_every`` then read; an actor-critic,
    ``ippo`` / ``mappo``, with a collector batch of E worlds x ceil(frames_per_batch / E)
    steps; the Q-table, ``tabular``, E worlds of its compiled table, updated world by world
    within a step)."""
    update_every: int = _role(1, "learning", "network")
    """A ``layouts`` run's update rounds: ``updates_per_step`` updates after every
    ``update_every``-th stored transition (its ``envs`` worlds store ``envs`` per step)."""
    curriculum: str = _role("uniform", "learning", "network")
    """How a ``layouts`` run (one robot; agent dqn, ippo or mappo) picks each episode's
    level: "uniform" (every level alike) or "plr" (Robust Prioritised Level Replay: replays
    of the levels that score highest or were played longest ago are trained on, new levels
    are only scored; trainers/engines/curriculum.py)."""
    plr_replay: float = _role(0.5, "learning", "network")
    """``curriculum = "plr"``: the probability that an episode replays a scored level."""
    plr_staleness: float = _role(0.3, "learning", "network")
    """``curriculum = "plr"``: the weight of staleness (episodes since a level was last
    played) against the score rank in the replay draw."""
    plr_temperature: float = _role(0.3, "learning", "network")
    """``curriculum = "plr"``: beta of the rank prioritisation, ``(1 / rank)^(1 / beta)``."""
    plr_robust: bool = _role(True, "learning", "network")
    """``curriculum = "plr"``: the robust form (true: new levels are only scored, replays are
    trained on) or PLR's first form (false: every episode is trained on)."""
    plr_score: str = _role("value_loss", "learning", "network")
    """``curriculum = "plr"``: a level's score, "value_loss" (the mean positive value loss of
    its latest episode) or "learnability" (p (1 - p), p its episodes' share that delivered
    every piece)."""
    episodes: int = _role(500, "run")
    """Episodes per run (a thesis "simulation")."""
    seed: int = _role(0, "experiment")
    """Seed of the network initialisation, exploration and replay sampling."""

    hidden: int = _role(50, "learning", "network")
    """Width of each hidden layer; the output layer is linear."""
    hidden_layers: int = _role(1, "learning", "network")
    """Hidden layers of ``hidden`` units (1: the thesis's D-50-4)."""
    activation: str = _role("sigmoid", "learning", "network")
    """Hidden-layer activation: "sigmoid" (the thesis's) or "relu"."""
    network: str = _role("mlp", "learning", "network")
    """The Q-network: "mlp" (``hidden_layers`` of ``hidden`` units; the thesis's D-50-4) or
    "cnn" (``observation = "agnostic"`` only: two 3x3 convolutions of ``conv_channels``
    channels over the view, the second with stride 2, then that MLP on their output and the
    carried count; trainers/conv_network.py)."""
    conv_channels: int = _role(16, "learning", "network")
    """Channels of each of the CNN's two convolutions (``network = "cnn"``)."""
    dueling: bool = _role(False, "learning", "network")
    """A dueling output layer (Wang et al., 2016): a state value and one advantage per action,
    Q = V + advantage - mean advantage (the MLP's and the CNN's last layer)."""
    lr: float = _role(0.005, "learning", "network")
    """Adam learning rate."""
    gamma: float = _role(0.95, "learning")
    """Discount factor."""
    buffer_size: int = _role(10_000, "learning")
    """Replay memory capacity in transitions; no learning until it is full (a fleet's memory
    is ceil(buffer_size / n_robots) team rows of n_robots transitions each)."""
    batch_size: int = _role(100, "learning", "network")
    """Minibatch size of one update, in transitions (a fleet's minibatch is
    ceil(batch_size / n_robots) team rows of n_robots transitions each)."""
    updates_per_step: int = _role(1, "learning", "network")
    """Gradient updates per env step (the thesis did 100 single-transition steps)."""
    frames_per_batch: int = _role(10, "learning", "network")
    """Env steps the collector gathers between update rounds (1 = update after every step)."""
    eps_init: float = _role(1.0, "learning")
    """Epsilon when the memory is full and decay begins."""
    eps_decay: float = _role(0.995, "learning")
    """Factor applied to epsilon after each episode that ends with the memory full."""
    eps_min: float = _role(0.2, "learning")
    """Floor of epsilon."""
    warmup_episodes: int | None = _role(None, "learning")
    """Episodes after which the epsilon decay (and, for the DQN, learning) begins even if the
    replay memory is not full yet; None: only once it is full (the thesis). On a map whose random
    episodes are short, 500 episodes may never fill the memory, and the thesis's agent
    never learns."""
    greedy_every: int = _role(0, "learning", "network")
    """Every this many episodes, play one greedy episode with the weights of that moment and
    keep the best; the run's policy (its saved network, the summary's greedy episode and
    result) is the better of those and the final weights (trainers/engines/selection.py).
    Training is unchanged. 0: the final weights (the thesis). One map only, not ``layouts``
    (graded on held-out layouts, not on a greedy episode of its training map)."""
    target: str = _role("none", "learning", "network")
    """Target network: "none" (the thesis), "hard" (copy every target_interval updates), "soft"."""
    target_interval: int = _role(100, "learning", "network")
    """Updates between hard target copies."""
    tau: float = _role(0.01, "learning", "network")
    """Soft target update rate."""
    double: bool = _role(False, "learning", "network")
    """Double DQN (needs a target network; "dqn" only)."""
    agent_id: bool = _role(False, "learning", "network")
    """Append a one-hot robot index to each robot's observation (fleets; off keeps the
    thesis's input widths)."""
    mixing_embed: int = _role(32, "learning", "qmix")
    """Width of the QMixer's mixing layer ("qmix" only)."""
    mixing_state: str = _role("compact", "learning", "qmix")
    """The global state QMIX's hypernetworks read ("qmix"), and MAPPO's critic ("mappo"):
    "compact", every robot's
    pieces array and position (the map is fixed, so they fix what every window shows; n x
    (P + 2) numbers), "observations", every robot's whole observation (n x D), or "world",
    the env's world state (docs/RULES.md section 6.5: the walls, goal and pieces layers, a
    layer per robot and who holds which piece; (3 + n) H W + P n numbers)."""
    ppo_epochs: int = _role(4, "learning", "ppo")
    """Passes over each collected batch ("ippo" / "mappo"), in minibatches of
    ceil(batch_size / n_robots) env steps."""
    clip_epsilon: float = _role(0.2, "learning", "ppo")
    """PPO's clip of the probability ratio ("ippo" / "mappo")."""
    entropy_coef: float = _role(0.01, "learning", "ppo")
    """Weight of the policy's entropy bonus in the loss ("ippo" / "mappo")."""
    gae_lambda: float = _role(0.95, "learning", "ppo")
    """Lambda of the generalised advantage estimate ("ippo" / "mappo")."""
    truncation_as_terminal: bool = _role(False, "learning")
    """Treat the step limit as terminal (no bootstrap), as the thesis's Algorithm 3 does."""
    tabular_lr: float = _role(1.0, "learning", "tabular")
    """Learning rate alpha of the tabular baseline (1 suits the deterministic world)."""
    supervised_loss: str = _role("values", "learning", "supervised")
    """What ``agent = "supervised"`` learns from each state's exact optimal action values Q*
    (value iteration at ``gamma`` over its layout's compiled table): "values" (the network
    regresses Q* of every action, squared error) or "actions" (cross-entropy on the optimal
    action, ties to the lowest, as greedy play breaks them)."""
    tabular_init: str = _role("optimistic", "learning", "tabular")
    """Initial Q-values of the tabular baseline: "optimistic" (every entry starts above any
    return, so untried actions look best until tried, and the transitions seen are replayed
    after each episode: the table explores every reachable state) or "zero" (the plain
    Q-table, which can settle on part of the pieces)."""

    out: str | None = _role(None, "run")
    """Run directory; None (or "") makes runs/<map>-<agent>-seed<seed>-<time>."""
    checkpoint_every: int = _role(50, "run")
    """Episodes between checkpoints (one is always written at the end). In a batch of
    simulations: episodes of the slowest simulation still learning."""
    tensorboard: bool = _role(False, "run")
    """Also log scalars through TorchRL's TensorboardLogger (needs tensorboard)."""
    quiet: bool = _role(False, "run")
    """No progress (a bar on a terminal, else a line on stderr every 5 seconds)."""
    plot: bool = _role(True, "run")
    """Draw ``learning_curve.png`` at the end of the run (matplotlib, about 0.1 s a run);
    false leaves it out, for sweeps of many short runs (its data stays in ``metrics.csv``)."""

    def __init__(self, world: WorldSettings | dict | None = None, **values: Any) -> None:
        unknown = sorted(set(values) - set(FIELD_ORDER))
        if unknown:
            raise TypeError(f"TrainConfig got an unexpected keyword argument {unknown[0]!r}")
        if world is None:
            world = WorldSettings()
        elif isinstance(world, dict):
            world = WorldSettings(**world)
        elif not isinstance(world, WorldSettings):
            raise TypeError(f"world must be a WorldSettings or a dict, got {world!r}")
        changes = {name: values.pop(name) for name in WORLD_FIELDS if name in values}
        self.world = dataclasses.replace(world, **changes) if changes else world
        for f in dataclasses.fields(TrainConfig):
            if f.name != "world":
                setattr(self, f.name, values.get(f.name, f.default))

    def validate(self) -> TrainConfig:
        """Check every field; raises :class:`ConfigError` naming the first bad one."""
        for name in BOOL_FIELDS:
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"{name} must be a boolean (true or false), got {getattr(self, name)!r}"
                )
        if self.out is not None and not isinstance(self.out, str):
            raise ConfigError(f"out must be a folder path (a string), got {self.out!r}")
        _choice("agent", self.agent, AGENTS)
        _choice("engine", self.engine, ENGINES)
        _choice("target", self.target, TARGETS)
        _choice("tabular_init", self.tabular_init, TABULAR_INITS)
        _choice("collect", self.collect, COLLECT_MODES)
        _choice("observation", self.observation, OBSERVATIONS)
        _choice("activation", self.activation, ACTIVATIONS)
        _choice("network", self.network, NETWORKS)
        _int("conv_channels", self.conv_channels, 1)
        if self.network == "cnn" and self.observation != "agnostic":
            raise ConfigError(
                "network = cnn reads the agnostic observation's view; set observation = agnostic"
            )
        if self.network == "mlp" and self.conv_channels != TrainConfig.conv_channels:
            raise ConfigError("conv_channels is read by network = cnn only; drop it")
        self._validate_layouts()
        network = self.agent in NETWORK_AGENTS + PPO_AGENTS + ("supervised",)
        defaults = FIELDS_BY_NAME
        _choice("supervised_loss", self.supervised_loss, SUPERVISED_LOSSES)
        if self.agent in PPO_AGENTS:
            self._validate_ppo()
        elif self.agent == "supervised":
            self._validate_supervised()
        else:
            own = TABULAR_FIELDS if network else tuple(
                name for name in NETWORK_FIELDS if name not in TABULAR_READS
            )  # fmt: skip
            foreign = own + PPO_FIELDS
            foreign += SUPERVISED_FIELDS
            for name in foreign:
                if getattr(self, name) != defaults[name].default:
                    users = "ippo or mappo" if name in PPO_FIELDS else "supervised" if (
                        name in SUPERVISED_FIELDS
                    ) else (
                        "tabular" if network else "dqn"
                    )  # fmt: skip
                    raise ConfigError(
                        f"{name} is not used by agent = {self.agent}; drop it (it applies "
                        f"to agent = {users})"
                    )
        if self.agent != "qmix" and self.mixing_embed != defaults["mixing_embed"].default:
            raise ConfigError(f"mixing_embed is used by agent = qmix only, not {self.agent}")
        _choice("mixing_state", self.mixing_state, MIXING_STATES)
        if self.agent not in ("qmix", "mappo") and (
            self.mixing_state != defaults["mixing_state"].default
        ):
            raise ConfigError(
                f"mixing_state is the global state of agent = qmix's mixer or agent = mappo's "
                f"critic; {self.agent} has neither"
            )
        if (
            self.agent in ("qmix", "mappo")
            and self.mixing_state == "compact"
            and not (self.pieces_array or self.position)
        ):
            raise ConfigError(
                "mixing_state = 'compact' reads each robot's pieces array and position; "
                "with pieces_array and position both false use mixing_state = 'observations'"
            )
        if self.agent in ("vdn", "qmix") and self.double:
            raise ConfigError(
                f"double = true is for agent = dqn; {self.agent} (TorchRL's QMixerLoss) "
                "takes the target network's own greedy action"
            )
        k = self.vision
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or (k and k % 2 == 0):
            # the world's own message (warehouse.ObservationConfig), word for word
            raise ConfigError(f"vision must be 0 or a positive odd integer, got {k!r}")
        if self.n_robots is not None:
            _int("n_robots", self.n_robots, 1)
        _int("trail", self.trail, 0)
        if self.trail and self.observation != "agnostic":
            # the world's own message (warehouse.ObservationConfig)
            raise ConfigError(
                f"trail={self.trail} is a layer of the agnostic view; set observation='agnostic'"
            )
        if self.capacity is not None:
            _int("capacity", self.capacity, 1)
            if self.agent == "tabular":
                raise ConfigError(
                    "capacity is for the network agents and the actor-critics; the Q-table "
                    "(agent = tabular) indexes the thesis's states"
                )
            if self.layouts is not None:
                raise ConfigError("capacity trains on one map (map = ...), not on layouts")
        _int("greedy_every", self.greedy_every, 0)
        if self.greedy_every and self.layouts is not None:
            raise ConfigError(
                "greedy_every picks a policy by its greedy episode on the run's map; a layouts "
                "run is graded on held-out layouts (warehouse evaluate --layouts)"
            )
        if self.warmup_episodes is not None:
            _int("warmup_episodes", self.warmup_episodes, 1)
            if self.agent in ("vdn", "qmix"):
                raise ConfigError(
                    f"warmup_episodes is for agent = dqn or tabular; {self.agent} (TorchRL's "
                    "QMixerLoss, one loss over a batch of simulations) starts once the memory "
                    "is full"
                )
        for name in (
            "max_steps",
            "episodes",
            "hidden",
            "buffer_size",
            "batch_size",
            "frames_per_batch",
            "target_interval",
            "checkpoint_every",
            "mixing_embed",
            "hidden_layers",
            "envs",
            "update_every",
        ):
            _int(name, getattr(self, name), 1)
        _int("updates_per_step", self.updates_per_step, 0)
        _int("seed", self.seed, 0)
        _float("lr", self.lr, 0.0, math.inf, low_open=True)
        _float("tabular_lr", self.tabular_lr, 0.0, 1.0, low_open=True)
        _float("gamma", self.gamma, 0.0, 1.0)
        for name in ("eps_init", "eps_decay", "eps_min"):
            _float(name, getattr(self, name), 0.0, 1.0)
        _float("tau", self.tau, 0.0, 1.0, low_open=True)
        if self.eps_min > self.eps_init:
            raise ConfigError(
                f"eps_min ({self.eps_min}) must not exceed eps_init ({self.eps_init})"
            )
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"batch_size ({self.batch_size}) must not exceed buffer_size ({self.buffer_size})"
            )
        if self.double and self.target == "none":
            raise ConfigError("double = true needs a target network: set target to hard or soft")
        if not isinstance(self.map, str) or not self.map:
            raise ConfigError(f"map must be a map name or path, got {self.map!r}")
        if network and not (self.vision or self.pieces_array or self.position):
            raise ConfigError(
                "the observation is empty: vision = 0 with pieces_array and position off; "
                "keep at least one"
            )
        return self

    def _validate_ppo(self) -> None:
        """The actor-critics' fields: PPO's own in range, and nothing they do not read."""
        defaults = FIELDS_BY_NAME
        if self.dueling:  # a reason of its own, not "no replay memory"
            raise ConfigError(
                f"dueling = true is not built for agent = {self.agent}: its actor gives "
                "logits and its critic one value (no advantages to split)"
            )
        for f in config_fields():
            if f.metadata["readers"] == "ppo" or f.name in PPO_READS or f.name == "mixing_state":
                continue
            if getattr(self, f.name) != defaults[f.name].default:
                raise ConfigError(
                    f"{f.name} is not used by agent = {self.agent} (TorchRL's ClipPPOLoss, "
                    "on-policy: no replay memory, epsilon or target network); drop it"
                )
        _int("envs", self.envs, 1)
        _int("ppo_epochs", self.ppo_epochs, 1)
        _float("clip_epsilon", self.clip_epsilon, 0.0, 1.0, low_open=True)
        _float("entropy_coef", self.entropy_coef, 0.0, math.inf)
        _float("gae_lambda", self.gae_lambda, 0.0, 1.0)

    def _validate_supervised(self) -> None:
        """The supervised learner's fields: a layout source, and nothing it does not read."""
        defaults = FIELDS_BY_NAME
        if self.layouts is None:
            raise ConfigError(
                "agent = supervised learns from the exact values of a layout source's levels: "
                "set layouts (a generator spec, or map names: layouts = simple_3 for one map)"
            )
        for f in config_fields():
            if f.metadata["readers"] == "supervised" or f.name in SUPERVISED_READS:
                continue
            if getattr(self, f.name) != defaults[f.name].default:
                raise ConfigError(
                    f"{f.name} is not used by agent = supervised (it regresses the exact "
                    "optimal values of every reachable state: no exploration, target network "
                    "or moving pieces); drop it"
                )
        _int("update_every", self.update_every, 1)

    def _validate_curriculum(self) -> None:
        """``curriculum`` and its ``plr_*`` fields (a ``layouts`` run)."""
        if self.curriculum not in CURRICULA:
            raise ConfigError(
                f"curriculum must be one of {', '.join(CURRICULA)}, got {self.curriculum!r}"
            )
        if self.plr_score not in PLR_SCORES:
            raise ConfigError(
                f"plr_score must be one of {', '.join(PLR_SCORES)}, got {self.plr_score!r}"
            )
        _float("plr_replay", self.plr_replay, 0.0, 1.0)
        _float("plr_staleness", self.plr_staleness, 0.0, 1.0)
        _float("plr_temperature", self.plr_temperature, 0.0, math.inf, low_open=True)
        if self.curriculum == "plr" and self.agent not in ("dqn", "ippo", "mappo"):
            raise ConfigError(
                f"curriculum = plr is built for agent = dqn, ippo or mappo; got {self.agent}"
            )

    def _validate_layouts(self) -> None:
        """The many-maps fields: a readable source, an observation that fits every layout
        it can draw, and ``envs`` / ``piece_motion`` only where they are read."""
        _float("piece_motion", self.piece_motion, 0.0, 1.0)
        if not isinstance(self.observation_max, str):
            raise ConfigError(
                f"observation_max must be ROWSxCOLS:pPIECES like 10x10:p5, got "
                f"{self.observation_max!r}"
            )
        reads_world = (
            self.layouts is not None
            or self.observation == "agnostic"
            or self.observation_max != field_default("observation_max")
        )
        if not reads_world:  # the thesis's one map: nothing here needs the world package
            self._no_layout_fields()
            return
        import warehouse

        try:
            limits = warehouse.types.observation_max_of(self.observation_max)
            warehouse.ObservationConfig(
                3, kind="agnostic", max_rows=limits[0], max_cols=limits[1], max_pieces=limits[2]
            )
        except ValueError as error:
            raise ConfigError(f"observation_max: {error}") from None
        if self.network == "cnn" and min(limits[:2]) < 3:
            raise ConfigError(
                f"network = cnn reads a view of at least 5x5 cells: observation_max must be "
                f"at least 3x3, got {self.observation_max}"
            )
        if self.layouts is None:
            self._no_layout_fields()
            return
        self._validate_curriculum()
        if self.agent not in NETWORK_AGENTS + PPO_AGENTS + ("supervised",):
            raise ConfigError(
                f"layouts trains agent = {', '.join(NETWORK_AGENTS + PPO_AGENTS)} or "
                f"supervised; got agent = {self.agent}"
            )
        try:
            source = warehouse.layout_source(self.layouts)
        except (ValueError, warehouse.MapError) as error:
            raise ConfigError(f"layouts: {error}") from None
        if self.n_robots is not None and self.n_robots != source.n_robots:
            raise ConfigError(
                f"n_robots = {self.n_robots} with layouts {source.spec}: a run on layouts "
                f"trains their robots (at most {source.n_robots}); leave n_robots unset"
            )
        if source.n_robots != 1 and self.curriculum == "plr":
            raise ConfigError(
                f"layouts {source.spec} have {source.n_robots} robots; curriculum = plr "
                "scores one robot's episodes"
            )
        if source.n_robots != 1 and self.agent == "supervised":
            raise ConfigError(
                f"layouts {source.spec} have {source.n_robots} robots; agent = supervised "
                "learns one robot's optimal action values"
            )
        if self.mixing_state == "world" and self.agent in ("qmix", "mappo"):
            raise ConfigError(
                f"mixing_state = 'world' is not built for layout sources (layouts "
                f"{source.spec}); use mixing_state = 'compact' or 'observations'"
            )
        if self.observation == "thesis" and not _one_map(source):
            raise ConfigError(
                "observation = thesis is tied to one map (its pieces array and position); "
                "layouts that vary need observation = agnostic"
            )
        rows, cols = source.max_shape
        if self.observation == "agnostic" and (
            rows > limits[0] or cols > limits[1] or source.max_pieces > limits[2]
        ):
            raise ConfigError(
                f"layouts {source.spec} reach {rows}x{cols} with {source.max_pieces} pieces, "
                f"beyond observation_max {self.observation_max} (raise it)"
            )

    def _no_layout_fields(self) -> None:
        """Without ``layouts``, the fields only runs on many maps read keep their defaults
        (``envs`` is any learner's batched worlds of its one map; ``update_every`` is read
        with them)."""
        many = isinstance(self.envs, int) and not isinstance(self.envs, bool) and self.envs > 1
        curriculum = (
            "curriculum", "plr_replay", "plr_staleness", "plr_temperature", "plr_score",
            "plr_robust",
        )  # fmt: skip
        names = ("piece_motion",) if many else ("piece_motion", "update_every")
        for name in (*names, *curriculum):
            if getattr(self, name) != field_default(name):
                raise ConfigError(
                    f"{name} is read by runs on many maps only; set layouts (a generator "
                    "spec, or map names: layouts = simple_3 for one map)"
                )

    @classmethod
    def preset(cls, name: str, **changes: Any) -> TrainConfig:
        """The config of preset ``name`` ("thesis" or "strong"; :mod:`trainers.presets`)
        with ``changes`` on top, e.g. ``TrainConfig.preset("strong", map="complex_4")``."""
        values = {**preset_fields(name), **changes}
        return cls().replace(**without_unread(values, name, supervised_reads(), changes))

    @classmethod
    def from_toml(cls, path: str | Path, **changes: Any) -> TrainConfig:
        """The validated config of a TOML file (the fields of ``warehouse train --config``; a
        ``preset`` key fills in that preset's fields under the file's own), with ``changes``
        on top. A bad file or value raises :class:`ConfigError` naming the file and field."""
        return cls(**{**load_toml(path), **changes}).validate()

    @classmethod
    def from_saved(cls, data: dict[str, Any]) -> TrainConfig:
        """The config a run saved (``config.json``, a checkpoint): fields it predates get the
        value they had then (``FORMER_DEFAULTS``), so an older run resumes as it trained."""
        if not isinstance(data, dict):
            raise TypeError(f"a saved config is a table of fields, got {type(data).__name__}")
        data = flatten_world(data, "saved config")
        agent = data.get("agent", cls.agent)
        former = {
            name: value
            for name, (value, agents) in FORMER_DEFAULTS.items()
            if name not in data and agent in agents
        }
        return cls(**{**former, **data})

    def for_agent(self, agent: str) -> TrainConfig:
        """These settings for ``agent`` (a suite's experiment's learner): QMIX's mixer fields
        (``QMIX_FIELDS``) back at their defaults for any other agent, which does not read
        them."""
        changes: dict[str, Any] = {"agent": agent}
        if agent != "qmix":
            defaults = FIELDS_BY_NAME
            changes.update({name: defaults[name].default for name in QMIX_FIELDS})
        return self.replace(**changes)

    def to_dict(self) -> dict[str, Any]:
        """Every field, the world's flat among them (as ``config.json`` and checkpoints hold
        them), in :data:`FIELD_ORDER`."""
        return {name: getattr(self, name) for name in FIELD_ORDER}

    def world_table(self) -> dict[str, Any]:
        """The world's fields (:data:`WORLD_FIELDS`), as a config file's ``[world]`` table."""
        return dataclasses.asdict(self.world)

    def replace(self, **changes: Any) -> TrainConfig:
        unknown = set(changes) - field_names() - {"world"}
        if unknown:
            raise ConfigError(f"unknown config field {sorted(unknown)[0]!r}")
        return dataclasses.replace(self, **changes)


#: Every config field, the world's flat in the place of ``world``, in the order of the
#: command line's flags, ``config.json`` and ``to_dict``.
FIELD_ORDER = tuple(
    name
    for f in dataclasses.fields(TrainConfig)
    for name in (
        [w.name for w in dataclasses.fields(WorldSettings)] if f.name == "world" else [f.name]
    )
)


def _world_field(name: str) -> property:
    def get(self: TrainConfig) -> Any:
        return getattr(self.world, name)

    def put(self: TrainConfig, value: Any) -> None:
        self.world = dataclasses.replace(self.world, **{name: value})

    return property(get, put, doc=f"``world.{name}`` (:class:`WorldSettings`).")


for _name in (f.name for f in dataclasses.fields(WorldSettings)):  # each reads through
    setattr(TrainConfig, _name, _world_field(_name))


def supervised_reads() -> frozenset[str]:
    """Every field the supervised learner reads (its own and ``SUPERVISED_READS``)."""
    return SUPERVISED_READS | set(SUPERVISED_FIELDS)


def config_fields() -> tuple[dataclasses.Field, ...]:
    """Every config field (TrainConfig's own and the world's, not ``world`` itself), in
    :data:`FIELD_ORDER`: what the command line, TOML files and the role lists are built from."""
    by_name = {f.name: f for f in dataclasses.fields(TrainConfig) if f.name != "world"}
    by_name.update({f.name: f for f in dataclasses.fields(WorldSettings)})
    return tuple(by_name[name] for name in FIELD_ORDER)


def field_default(name: str) -> Any:
    """The default of config field ``name`` (a world field's included)."""
    return _DEFAULTS[name]


_DEFAULTS = {f.name: f.default for f in config_fields()}
#: Every config field by name (a world field's included).
FIELDS_BY_NAME = {f.name: f for f in config_fields()}


#: The roles of a field (its ``metadata["role"]``; exactly one each, tested):
#: "experiment": what a suite's experiment sets (map, vision, seed, learner);
#: "world": the world a suite's map decides but a run may change (robots);
#: "learning": what decides the numbers learnt (the settings a preset chooses);
#: "run": where and how a run goes, not what it learns (files, logging, length, engine).
ROLES = ("experiment", "world", "learning", "run")
#: Who reads a field (its ``metadata["readers"]``): every agent ("all"), the agents on the
#: Q-network ("network"), QMIX alone ("qmix", a network agent), the tabular baseline, or the
#: actor-critics ("ppo"; which other fields they read is ``PPO_READS``), or the supervised
#: learner ("supervised"; ``SUPERVISED_READS``).
READERS = ("all", "network", "qmix", "tabular", "ppo", "supervised")


def fields_where(role: str | None = None, readers: tuple[str, ...] | None = None) -> tuple:
    """The names of TrainConfig's fields of ``role`` (any when None) read by ``readers`` (any
    when None), in declaration order."""
    return tuple(
        f.name
        for f in config_fields()
        if (role is None or f.metadata["role"] == role)
        and (readers is None or f.metadata["readers"] in readers)
    )


#: Fields only the network agents read; ``agent = "tabular"`` refuses them unless at default.
NETWORK_FIELDS = fields_where(readers=("network", "qmix"))
#: Fields only QMIX reads (its mixer); every other agent refuses them unless at default.
QMIX_FIELDS = fields_where(readers=("qmix",))
#: Fields only the tabular agent reads.
TABULAR_FIELDS = fields_where(readers=("tabular",))
#: Fields only the actor-critics (``PPO_AGENTS``) read.
PPO_FIELDS = fields_where(readers=("ppo",))
#: Fields only the supervised learner reads.
SUPERVISED_FIELDS = fields_where(readers=("supervised",))
#: The boolean fields (validated as such; TOML true / false).
BOOL_FIELDS = tuple(f.name for f in config_fields() if f.type == "bool")


def field_names() -> set[str]:
    return {f.name for f in config_fields()}


@functools.cache
def field_docs() -> dict[str, str]:
    """The docstring under each field, read from this file's source (once a process: every
    command line parser asks for them)."""
    import ast
    import inspect

    docs: dict[str, str] = {}
    for cls in (WorldSettings, TrainConfig):
        body = ast.parse(inspect.getsource(cls)).body[0].body
        for node, after in zip(body, body[1:]):
            if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr):
                docs[node.target.id] = after.value.value
    docs.pop("world")
    return docs


def read_toml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """The TOML document at ``path``; unreadable or invalid files raise :class:`ConfigError`."""
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except OSError as error:
        raise ConfigError(f"{path}: cannot read the {what} ({error.strerror})") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (the {what} must be UTF-8 TOML)") from None


def load_toml(
    path: str | Path, preset: str | None = None, default_preset: str | None = None
) -> dict[str, Any]:
    """Config fields from a TOML file (top-level keys); unknown keys are errors. A
    ``preset = "NAME"`` key fills in that preset's fields under the file's own (``preset``,
    a command line's ``--preset``, replaces the file's choice; ``default_preset`` applies
    when neither names one)."""
    return config_values(read_toml(path), path, preset, default_preset)


def command_line_values(
    preset: str | None, config_path: str | Path | None, default_preset: str | None = None
) -> tuple[str | None, dict[str, Any]]:
    """The config fields a command line's ``--preset`` and ``--config`` give, in the one
    precedence of every command (defaults < preset < config file < flags; the caller puts its
    flags on top), and the name of the preset they follow (None: the thesis's defaults).
    ``default_preset`` applies when neither the flag nor the file names one."""
    if config_path:
        data = read_toml(config_path)
        named = data.get("preset")
        chosen = preset or (named if isinstance(named, str) else None) or default_preset
        return chosen, config_values(data, config_path, preset, default_preset)
    chosen = preset or default_preset
    return chosen, preset_fields(chosen) if chosen else {}


#: The fields that describe the world a run trains in: the map or layout source, the robots,
#: what each robot observes, the collect rule, the capacity, the step limit and the pieces'
#: motion. A config file may hold them in a ``[world]`` table (README, "Training").
WORLD_FIELDS = tuple(f.name for f in dataclasses.fields(WorldSettings))


def flatten_world(data: dict[str, Any], where: str | Path) -> dict[str, Any]:
    """The one upgrade of a table of config fields: its ``world`` table (a config file's
    ``[world]``, a saved config's ``"world"``) merged into the flat fields that every older
    file and checkpoint holds; a table without one is returned as it is. A ``[world]`` key
    that is no world field (:data:`WORLD_FIELDS`), or a field given both there and at the top
    level, raises :class:`ConfigError` naming it and ``where``."""
    world = data.get("world")
    if world is None:
        return data
    if not isinstance(world, dict):
        raise ConfigError(
            f"{where}: world must be a table of world fields ([world]), got {world!r}"
        )
    unknown = sorted(set(world) - set(WORLD_FIELDS))
    if unknown:
        where_else = " (a top-level field, not a world one)" if unknown[0] in field_names() else ""
        raise ConfigError(f"{where}: [world] has no field {unknown[0]!r}{where_else}")
    both = sorted(set(world) & set(data))
    if both:
        raise ConfigError(f"{where}: {both[0]} is given both in [world] and at the top level")
    return {**{k: v for k, v in data.items() if k != "world"}, **world}


def config_values(
    data: dict[str, Any],
    path: str | Path,
    preset: str | None = None,
    default_preset: str | None = None,
) -> dict:
    """:func:`load_toml` on a document already read from ``path``."""
    data = flatten_world(data, path)
    unknown = set(data) - field_names() - {"preset"}
    if unknown:
        raise ConfigError(f"{path}: unknown config field {sorted(unknown)[0]!r}")
    return expand_preset(data, str(path), preset, default_preset, supervised_reads())


def _one_map(source: Any) -> bool:
    """Whether ``source`` plays one map (a list of one), so the thesis observation fits it."""
    from warehouse.layouts import MapListSource

    return isinstance(source, MapListSource) and source.levels_in("train") == 1


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")


def _int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _float(name: str, value: Any, low: float, high: float, low_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        upper = "inf)" if high == math.inf else f"{high}]"
        raise ConfigError(f"{name} must be a number in {bracket}{low}, {upper}, got {value!r}")


__all__ = [
    "TrainConfig",
    "WorldSettings",
    "config_fields",
    "field_default",
    "WORLD_FIELDS",
    "flatten_world",
    "ConfigError",
    "command_line_values",
    "load_toml",
    "field_names",
    "field_docs",
]
