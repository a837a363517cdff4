"""Named sets of training fields: "thesis" (the defaults), "strong" (one robot,
docs/SCIENCE.md), "fleets" (the fleet learners, docs/FLEETS.md), "general" (one policy for
unseen maps, docs/GENERALISATION.md) and "ppo" (the actor-critics, docs/FLEETS.md).

A preset only sets fields of :class:`~trainers.config.TrainConfig`; the network (D-50-4) and
the budget (500 episodes of at most 500 steps) are the same in every preset but "general",
which trains a larger network on many maps for its own budget, and "ppo", whose actor and
critic are larger and whose episodes end at 100 steps. Precedence
everywhere: defaults < preset < the fields of a config file < command-line flags, so a
preset is a starting point that single fields can still change.

A preset may serve some agents only (``PRESET_AGENTS``); ``warehouse reproduce --suite
fleets`` starts from the fleets preset unless ``--preset`` or its config file names another
(``SUITE_PRESETS``).

The strong preset was chosen on the thesis's four bundled maps (experiments 3, 4 and 8 of
Table 4.2) and generated maps of the generator's seeds 0-99 (the tuning seeds); the
generated suite's maps come from seeds 1000 and up, which no tuning looked at
(docs/SCIENCE.md).
"""

from __future__ import annotations

from typing import Any

from .errors import ConfigError

#: Each preset's fields (the thesis's are the config defaults, so it changes none).
PRESETS: dict[str, dict[str, Any]] = {
    "thesis": {},
    "strong": {
        # One update of 400 transitions per env step at lr 0.02 (the thesis's Algorithm 3 did
        # 100 single-transition steps; one minibatch update of 100 at lr 0.005 is our default,
        # and learns too little from the same experience). The preset's first form, four
        # updates of 100 at lr 0.005, was optimally performed in 79 of the 80 reproduction
        # simulations; this one is in 80 of 80 in two thirds of the time, since an update's
        # cost here is mostly fixed, not per transition (docs/SCIENCE.md).
        "updates_per_step": 1,
        "batch_size": 400,
        "lr": 0.02,
        # stabilised by a target network copied every 25 updates (25 env steps) and Double
        # DQN's action selection
        "target": "hard",
        "target_interval": 25,
        "double": True,
        # gamma 0.98: at 0.95 the detour for a far piece is worth little more than going
        # home (simple_3 without vision settles for two of three pieces), and on larger maps
        # the 0.95-optimal policy skips pieces outright (the gamma ceiling); at 0.99 the
        # gaps between good and second-best actions shrink below what the network resolves
        # without vision (complex_2 takes a route two steps longer). docs/SCIENCE.md.
        "gamma": 0.98,
        # Learning starts after 100 episodes even if the memory of 10,000 is not full: on a
        # map whose goal lies next to the start, random episodes take a few steps, and 500
        # of them never fill it (the thesis's agent then never learns). On the thesis's
        # maps the memory fills sooner, so this changes nothing there.
        "warmup_episodes": 100,
    },
    "fleets": {
        # A soft target network (tau 0.01): without one, QMIX's bootstrapped team value runs
        # away on every fleet map (2 of 10 seeds on fleet_corridor, training episodes to the
        # step limit); with it, it is 5 of 5 there. The other learners train as well or better.
        "target": "soft",
        # A one-hot robot index in each observation: two robots that see the same window
        # can then act differently, so greedy robots that aim at the same cell stop refusing
        # each other forever (VDN deadlocked in 6 of 10 seeds on fleet_4 without it).
        "agent_id": True,
    },
}
PRESETS["general"] = {
    # One policy for maps it has never seen (docs/GENERALISATION.md): a new 5x5 to 7x7 layout
    # with 1 to 4 pieces every episode, seen through the agnostic observation (sized for
    # those maps, so the thesis's four maps fit it too), 32 worlds feeding one learner.
    "layouts": "generated:5-7x5-7:p1-4:w0.2",
    "observation": "agnostic",
    "observation_max": "7x7:p4",
    "envs": 32,
    "episodes": 12_000,
    "max_steps": 80,
    # A small CNN over the view (two 3x3 convolutions of 16 channels), then a wider, deeper
    # MLP with ReLU: the thesis's 32-50-4 cannot hold a map-agnostic value function over 508
    # inputs, and the CNN did better than the MLP alone on both seeds tried (66% and 69% of
    # the validation layouts against 60% and 57%; docs/GENERALISATION.md).
    "network": "cnn",
    "hidden": 256,
    "hidden_layers": 2,
    "activation": "relu",
    "lr": 0.001,
    "buffer_size": 50_000,
    "batch_size": 128,
    # 4 updates per 32 env steps: 12,000 episodes in about 10 minutes here, as good on the
    # validation layouts as twice the updates in 16 minutes (docs/GENERALISATION.md).
    "update_every": 8,
    # gamma stays the thesis's 0.95: its gamma-optimal policy still performs 96% of the
    # validation layouts optimally (benchmarks/action_gaps.py), and its larger action gaps
    # are easier to resolve than 0.97's (75% of the validation layouts against 66%, with the
    # CNN; docs/GENERALISATION.md).
    "eps_decay": 0.9995,
    "eps_min": 0.05,
    "target": "hard",
    "target_interval": 500,
    "double": True,
}
PRESETS["ppo"] = {
    # The actor-critics (agent = ippo / mappo; trainers/actor_critic.py), after TorchRL's
    # multi-agent recipe (sota-implementations/multiagent/mappo_ippo.py), scaled to a CPU:
    # batches of 1,000 env steps, 10 passes of minibatches of 100 env steps each, Adam 3e-4,
    # a wider, deeper network with ReLU, gamma 0.99 and GAE's lambda 0.9. Episodes end at 100 steps,
    # the recipe's length: an untrained policy's 500-step episodes would fill the first
    # batches with the same wandering. Tuned on fleet_3, seed 0 (docs/FLEETS.md).
    "hidden": 128,
    "hidden_layers": 2,
    "activation": "relu",
    "lr": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.9,
    "frames_per_batch": 1000,
    "batch_size": 200,
    "ppo_epochs": 10,
    "max_steps": 100,
}
PRESET_NAMES = tuple(PRESETS)
#: Agents a preset is for (presets not listed serve every network agent).
PRESET_AGENTS: dict[str, tuple[str, ...]] = {
    "strong": ("dqn",),
    "general": ("dqn", "supervised"),
    "fleets": ("dqn", "vdn", "qmix"),
    "ppo": ("ippo", "mappo"),
}
#: The preset a reproduction suite starts from when neither ``--preset`` nor its config file
#: names one (suites not listed: the thesis's settings).
SUITE_PRESETS: dict[str, str] = {"fleets": "fleets", "generalisation": "general"}


def preset_fields(name: str) -> dict[str, Any]:
    """The fields preset ``name`` sets; an unknown name raises ``ConfigError``."""
    if name not in PRESETS:
        raise ConfigError(f"preset must be one of {', '.join(PRESET_NAMES)}; got {name!r}")
    return dict(PRESETS[name])


def expand_preset(
    values: dict[str, Any],
    source: str,
    preset: str | None = None,
    default: str | None = None,
    reads: frozenset[str] | None = None,
) -> dict:
    """``values`` (fields of a config file, which may name ``preset``) with the preset's
    fields filled in underneath: the file's own fields win. ``preset`` (a command-line
    ``--preset``) replaces the file's choice; ``default`` applies when neither names one.
    ``source`` names the file in errors; ``reads``: the supervised learner's fields
    (:func:`without_unread`, for a file that trains it)."""
    values = dict(values)
    named = values.pop("preset", None)
    if named is not None and not isinstance(named, str):
        raise ConfigError(f"{source}: preset must be a preset name string, got {named!r}")
    chosen = preset if preset is not None else named if named is not None else default
    if chosen is None:
        return values
    try:
        merged = {**preset_fields(chosen), **values}
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
    return merged if reads is None else without_unread(merged, chosen, reads, keep=values)


def without_unread(
    values: dict[str, Any], preset: str | None, reads: frozenset[str], keep=()
) -> dict[str, Any]:
    """``values`` less the fields that ``preset`` set and the supervised learner does not
    read (``reads``: ``trainers.config.supervised_reads()``), when ``values`` trains it: the
    general preset for ``agent = "supervised"`` gives its network, layouts and budget, not
    its exploration and target network. Fields named in ``keep`` (the user's own), or
    changed from the preset's value, stay, to be refused by ``validate``."""
    if preset is None or values.get("agent") != "supervised":
        return values
    chosen = preset_fields(preset)
    return {
        name: value
        for name, value in values.items()
        if name in reads or name in keep or name not in chosen or chosen[name] != value
    }


def check_preset_agent(preset: str | None, agent: str) -> None:
    """Refuse a preset for an agent it does not serve (``PRESET_AGENTS``), in one line."""
    allowed = PRESET_AGENTS.get(preset or "thesis")
    if allowed is not None and agent not in allowed:
        raise ConfigError(
            f"the {preset} preset is for agent = {' or '.join(allowed)} (its fields train the "
            f"Q-network); drop it for agent = {agent}"
        )


__all__ = [
    "PRESETS",
    "PRESET_NAMES",
    "PRESET_AGENTS",
    "SUITE_PRESETS",
    "preset_fields",
    "expand_preset",
    "check_preset_agent",
    "without_unread",
]
