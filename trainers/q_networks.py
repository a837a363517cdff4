"""Which Q-network a config asks for: the one place that builds it and loads it back.

``network = "mlp"`` (the default; the thesis's D-50-4 and the deeper MLPs) is
:class:`~trainers.network.QNetwork`; ``network = "cnn"`` (the agnostic observation only) is
:class:`~trainers.conv_network.ConvQNetwork` over the view that ``observation_max`` sets. Both
take ``[S, B, D]`` float32 observations to ``[S, B, A]`` values (``dueling``: through a state
value and advantages, :func:`~trainers.network.dueling_values`) and write the same policy entries
(:func:`~trainers.network.policy_entries`).
"""

from __future__ import annotations

import warehouse

from .config import TrainConfig
from .conv_network import ConvQNetwork
from .network import QNetwork


def agnostic_view(config: TrainConfig, robots: int = 1) -> tuple[int, int, int]:
    """``(L, R, C)``: the layers and view size of ``config``'s agnostic observation."""
    rows, cols, pieces = warehouse.types.observation_max_of(config.observation_max)
    observation = warehouse.ObservationConfig(
        3, kind="agnostic", max_rows=rows, max_cols=cols, max_pieces=pieces, trail=config.trail
    )
    return (observation.layers(robots), *observation.view)


def make_q_network(
    config: TrainConfig,
    widths: list[int],
    seeds: list[int],
    n_actions: int,
    width: int | None = None,
    robots: int = 1,
) -> QNetwork | ConvQNetwork:
    """The S members' Q-network of ``config`` for inputs of ``widths`` (each member's own
    width, robot ids included), seeded with ``seeds``; ``width``: an MLP's padded input width
    (a batch its widest members left)."""
    if config.network == "cnn":
        return ConvQNetwork(
            widths,
            seeds,
            agnostic_view(config, robots),
            config.conv_channels,
            config.hidden,
            n_actions,
            config.hidden_layers,
            config.activation,
            config.dueling,
        )
    return QNetwork(
        widths,
        seeds,
        config.hidden,
        n_actions,
        config.hidden_layers,
        config.activation,
        width=width,
        dueling=config.dueling,
    )


def policy_network(entries: dict, config: TrainConfig) -> QNetwork | ConvQNetwork:
    """The one-member network of :func:`~trainers.network.policy_entries`' entries, shaped by
    ``config`` (its network, widths and layers; the output width is read from the weights).
    Raises ``KeyError`` for a missing entry, ``RuntimeError`` / ``ValueError`` for weights
    that do not fit."""
    state = entries["network"]
    prefix = "head." if config.network == "cnn" else ""
    actions = int(state[f"{prefix}w{config.hidden_layers + 1}"].shape[2]) - int(config.dueling)
    # a fleet's agnostic view has a robots layer (4 layers, one robot's 3; one more each with
    # a trail): the CNN's first convolution says which
    base = 4 + (1 if config.trail else 0)
    robots = 2 if "c1_weight" in state and state["c1_weight"].shape[2] == base else 1
    net = make_q_network(config, [int(entries["n_inputs"])], [0], actions, robots=robots)
    net.load_state_dict(state)
    return net


__all__ = ["agnostic_view", "make_q_network", "policy_network"]
