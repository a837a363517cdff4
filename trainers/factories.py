"""TorchRL factories: ``make_env``, ``make_model``, ``make_loss``, ``make_replay_buffer``.

Key layout (one robot or several; the PettingZoo group ``"robot"`` is the agent dimension):

- acting: ``("robot", "observation")`` float32 ``[n, D]`` -> ``("robot", "action_value")``
  ``[n, 4]`` -> ``("robot", "action")`` int64 ``[n]``; all robots share one network.
- learning: the loop flattens each collected batch ``[T]`` into per-robot transitions ``[T*n]``
  (dropping robots that had already finished) with plain keys ``observation``, ``action``,
  ``("next", "observation" | "reward" | "done" | "terminated")``, the layout ``DQNLoss``
  expects by default.
"""

from __future__ import annotations

import warnings

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import MLP, QValueModule
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate, ValueEstimators

import warehouse

from .config import TrainConfig
from .exploration import GROUP, ThesisEpsilonGreedy

OBS_KEY = (GROUP, "observation")
ACTION_VALUE_KEY = (GROUP, "action_value")


class WarehouseWrapper(PettingZooWrapper):
    """``PettingZooWrapper`` with ``agents`` as a plain property.

    The base class reaches ``agents`` through ``EnvBase.__getattr__`` on every step, about a
    seventh of its cost (TORCHRL_NOTES.md).
    """

    @property
    def agents(self) -> list[str]:
        return self._env.agents

    def _update_action_mask(self, td, observation_dict, info_dict):
        # The base class deep-copies every observation and info on each step to strip
        # "action_mask" entries; the warehouse has none, so there is nothing to strip.
        if not any(self.has_action_mask.values()):
            return observation_dict, info_dict
        return super()._update_action_mask(td, observation_dict, info_dict)


def make_world(config: TrainConfig) -> warehouse.WarehouseEnv:
    """The PettingZoo env of ``config``."""
    return config.world()


def make_env(config: TrainConfig, world: warehouse.WarehouseEnv | None = None) -> WarehouseWrapper:
    """The env wrapped for TorchRL. Fleets use masks so robots can finish at different times."""
    world = world or make_world(config)
    fleet = len(world.possible_agents) > 1
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return WarehouseWrapper(
            world,
            categorical_actions=True,
            use_mask=fleet,
            done_on_any=False if fleet else None,
            seed=config.seed,
        )


def make_network(config: TrainConfig, n_inputs: int) -> MLP:
    """The thesis MLP ``n_inputs - hidden - 4``: sigmoid hidden layer, linear output, Xavier
    uniform weights, zero biases, seeded by ``config.seed``."""
    generator_state = torch.random.get_rng_state()
    torch.manual_seed(config.seed)
    net = MLP(
        in_features=n_inputs,
        out_features=4,
        num_cells=[config.hidden],
        activation_class=torch.nn.Sigmoid,
    )
    for layer in net.modules():
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.xavier_uniform_(layer.weight)
            torch.nn.init.zeros_(layer.bias)
    torch.random.set_rng_state(generator_state)  # leave the global RNG as we found it
    return net


def make_model(config: TrainConfig, env: WarehouseWrapper):
    """Returns ``(net, actor, loss_actor)``: the MLP, the greedy grouped actor used for acting
    and evaluation, and a flat Q-value actor over the same parameters for ``DQNLoss``."""
    n_inputs = env.observation_spec[OBS_KEY].shape[-1]
    net = make_network(config, n_inputs)
    actor = TensorDictSequential(
        TensorDictModule(net, in_keys=[OBS_KEY], out_keys=[ACTION_VALUE_KEY]),
        QValueModule(
            action_value_key=ACTION_VALUE_KEY,
            out_keys=[(GROUP, "action"), ACTION_VALUE_KEY, (GROUP, "chosen_action_value")],
            spec=env.full_action_spec,
            action_space="categorical",
        ),
    )
    loss_actor = TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical"),
    )
    return net, actor, loss_actor


def make_exploration(config: TrainConfig, env: WarehouseWrapper) -> ThesisEpsilonGreedy:
    return ThesisEpsilonGreedy(
        n_actions=4,
        capacity=config.buffer_size,
        eps_init=config.eps_init,
        eps_decay=config.eps_decay,
        eps_min=config.eps_min,
        seed=config.seed + 1,
        use_mask=bool(getattr(env, "use_mask", False)),
    )


def make_loss(
    config: TrainConfig, loss_actor, reduction: str = "mean"
) -> tuple[DQNLoss, HardUpdate | SoftUpdate | None]:
    """``DQNLoss`` (MSE, TD(0) with ``config.gamma``) and its target updater, if any.

    ``reduction="none"`` keeps one loss per sample (the batched engine averages per member)."""
    loss = DQNLoss(
        loss_actor,
        loss_function="l2",
        delay_value=config.target != "none",
        double_dqn=config.double,
        action_space="categorical",
        reduction=reduction,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
    if config.target == "hard":
        updater = HardUpdate(loss, value_network_update_interval=config.target_interval)
    elif config.target == "soft":
        updater = SoftUpdate(loss, tau=config.tau)
    else:
        updater = None
    return loss, updater


def make_optimizer(config: TrainConfig, loss: DQNLoss) -> torch.optim.Adam:
    """Adam over the online network; the fused kernel is the same algorithm, faster on CPU."""
    return torch.optim.Adam(loss.parameters(), lr=config.lr, fused=True)


def make_replay_buffer(config: TrainConfig) -> ReplayBuffer:
    """Uniform replay of ``config.buffer_size`` transitions, oldest replaced first.

    The minibatch size is passed at sampling time (``config.batch_size``), so one call can draw
    the minibatches of several updates."""
    generator = torch.Generator().manual_seed(config.seed + 2)
    return ReplayBuffer(storage=LazyTensorStorage(config.buffer_size), generator=generator)


def flatten_transitions(batch: TensorDictBase, truncation_as_terminal: bool) -> TensorDict:
    """Per-robot transitions ``[T*n]`` from a collected batch ``[T]`` of grouped data.

    Robots that had finished before a step (``("robot", "mask")`` False) are dropped. With
    ``truncation_as_terminal`` the step limit stops bootstrapping, as in the thesis.
    """
    n_obs = batch.get(OBS_KEY).shape[-1]
    group, nxt = batch.get(GROUP), batch.get(("next", GROUP))
    terminated = nxt.get("terminated")
    if truncation_as_terminal:
        terminated = nxt.get("done")
    flat = TensorDict(
        {
            "observation": group.get("observation").reshape(-1, n_obs),
            "action": group.get("action").reshape(-1),
            "next": {
                "observation": nxt.get("observation").reshape(-1, n_obs),
                "reward": nxt.get("reward").reshape(-1, 1),
                "done": nxt.get("done").reshape(-1, 1),
                "terminated": terminated.reshape(-1, 1),
            },
        },
        batch_size=[group.get("action").numel()],
    )
    if "mask" in group:
        flat = flat[group.get("mask").reshape(-1)]
    return flat
