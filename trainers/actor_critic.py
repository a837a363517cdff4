"""The actor-critic learners: IPPO and MAPPO on TorchRL's ``ClipPPOLoss``, for one robot or a
fleet (EPyMARL's names; TorchRL's ``sota-implementations/multiagent/mappo_ippo.py``).

The robots share one actor: the Q-network of the same settings, of one member
(:func:`~trainers.q_networks.make_q_network`: the same MLP as the Q-learners', ``hidden`` x
``hidden_layers`` with ``activation``, or with ``network = "cnn"`` the CNN over the agnostic
view before it), whose outputs are the logits of a categorical policy over the moves, read per
robot (with a one-hot robot id when ``agent_id``). Its weights are the run's policy, written in
the one policy format (:func:`~trainers.network.policy_entries`): greedy play takes the most
probable move, as a Q-learner's takes the best value. The critic is a second network of the
same shape with one output: each robot's value of its own observation (``ippo``, decentralised;
the CNN too with ``network = "cnn"``), or one value of the team's global state for every robot
(``mappo``, centralised, always an MLP; the state is ``mixing_state``'s: "compact" every
robot's pieces array and position, "observations" every robot's whole observation, "world" the
env's world state, docs/RULES.md section 6.5).

Each collected batch of ``frames_per_batch`` env steps gets TorchRL's GAE
(``gamma``, ``gae_lambda``; robots' own rewards and done flags), then ``ppo_epochs`` passes
of minibatches of ``ceil(batch_size / n)`` env steps (n robots each) through the loss (clip
``clip_epsilon``, entropy bonus ``entropy_coef``) and Adam (``lr``), gradients clipped to
norm :data:`MAX_GRAD_NORM`. A robot that has left the grid (``finished = "leave"``) is masked
out of every term of the loss. Seeds: the actor from ``s + NETWORK_SEED``, the critic from
``s + CRITIC_SEED``, minibatch order from ``s + REPLAY_SEED``; the sampled actions come from
torch's global generator, seeded with ``s + EXPLORATION_SEED`` at the start of a run and
kept in the checkpoint.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from warehouse import n_actions

from .config import TrainConfig
from .keys import GROUP, MASK_KEY, NETWORK_SEED, OBS_KEY, REPLAY_SEED, WORLD_STATE_KEY
from .network import QNetwork, RobotQ, robot_ids
from .q_networks import make_q_network

#: The critic's weights of a simulation with seed s come from ``s + CRITIC_SEED``.
CRITIC_SEED = 5
#: Gradients are clipped to this norm before each Adam step (the TorchRL recipe's).
MAX_GRAD_NORM = 1.0
LOGITS_KEY = (GROUP, "logits")
LOG_PROB_KEY = (GROUP, "sample_log_prob")
VALUE_KEY = (GROUP, "state_value")
ACTION_KEY = (GROUP, "action")


class SharedActor(nn.Module):
    """Every robot's logits from its own observation: ``[..., n, D]`` -> ``[..., n, A]``."""

    def __init__(self, net: QNetwork, robots: int, agent_id: bool) -> None:
        super().__init__()
        self.robot_q = RobotQ(net, robots, agent_id)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.robot_q(obs.unsqueeze(0)).squeeze(0)


class Critic(nn.Module):
    """Values ``[..., n, 1]``: each robot's of its own observation (``central`` None), or one
    of the global state for every robot: ``central`` "observations" (``[..., n, D]``
    flattened), "compact" (each observation less its first ``skip`` columns, flattened) or
    "world" (the world state ``[..., D_state]``, the second input)."""

    def __init__(
        self, net: QNetwork, robots: int, agent_id: bool, central: str | None, skip: int = 0
    ) -> None:
        super().__init__()
        self.net, self.robots, self.central, self.skip = net, robots, central, skip
        self.per_robot = RobotQ(net, robots, agent_id) if central is None else None

    def forward(self, obs: torch.Tensor, state: torch.Tensor | None = None) -> torch.Tensor:
        if self.per_robot is not None:
            return self.per_robot(obs.unsqueeze(0)).squeeze(0)
        if self.central == "world":
            team = state
        elif self.central == "compact":
            team = obs[..., self.skip :].flatten(-2)
        else:
            team = obs.flatten(-2)
        value = self.net(team.reshape(1, -1, team.shape[-1])).reshape(*team.shape[:-1], 1, 1)
        return value.expand(*team.shape[:-1], self.robots, 1)


class PPOLearner:
    """IPPO or MAPPO (``config.agent``) for ``robots`` robots with ``width``-wide
    observations; ``vision_columns``: the observation's leading vision columns (the compact
    state skips them); ``state_width``: the world state's length (``mixing_state = "world"``);
    ``masked``: the env writes ``("robot", "mask")``."""

    def __init__(
        self,
        config: TrainConfig,
        robots: int,
        width: int,
        vision_columns: int = 0,
        state_width: int = 0,
        masked: bool = False,
    ) -> None:
        self.config, self.robots, self.masked = config, robots, masked
        ids = robot_ids(config.agent_id, robots)
        shape = (config.hidden, n_actions(config.collect), config.hidden_layers, config.activation)
        # the MLP, or (network = "cnn", the agnostic view) the CNN before it: the Q-network
        # of the same settings, its outputs the logits
        self.actor_net = make_q_network(
            config, [width + ids], [config.seed + NETWORK_SEED], shape[1], robots=robots
        )
        central = None if config.agent == "ippo" else config.mixing_state
        critic_width = {
            None: width + ids,
            "observations": robots * width,
            "compact": robots * (width - vision_columns),
            "world": state_width,
        }[central]
        hidden, _, layers, activation = shape
        if central is None:  # each robot's value of its own observation: the actor's network
            self.critic_net = make_q_network(
                config, [critic_width], [config.seed + CRITIC_SEED], 1, robots=robots
            )
        else:  # a team state is no view: an MLP
            self.critic_net = QNetwork(
                [critic_width], [config.seed + CRITIC_SEED], hidden, 1, layers, activation
            )
        actor = TensorDictModule(
            SharedActor(self.actor_net, robots, ids > 0), in_keys=[OBS_KEY], out_keys=[LOGITS_KEY]
        )
        self.policy = ProbabilisticActor(
            actor,
            in_keys={"logits": LOGITS_KEY},
            out_keys=[ACTION_KEY],
            distribution_class=torch.distributions.Categorical,
            return_log_prob=True,
            log_prob_key=LOG_PROB_KEY,
        )
        critic_keys = [OBS_KEY] + ([WORLD_STATE_KEY] if central == "world" else [])
        self.critic = TensorDictModule(
            Critic(self.critic_net, robots, ids > 0, central, vision_columns),
            in_keys=critic_keys,
            out_keys=[VALUE_KEY],
        )
        self.loss = ClipPPOLoss(
            self.policy,
            self.critic,
            clip_epsilon=config.clip_epsilon,
            entropy_coeff=config.entropy_coef,
            normalize_advantage=False,
            reduction="none",
        )
        self.loss.set_keys(
            reward=(GROUP, "reward"),
            action=ACTION_KEY,
            sample_log_prob=LOG_PROB_KEY,
            value=VALUE_KEY,
            done=(GROUP, "done"),
            terminated=(GROUP, "terminated"),
        )
        self.loss.make_value_estimator(
            ValueEstimators.GAE, gamma=config.gamma, lmbda=config.gae_lambda
        )
        self.optimiser = torch.optim.Adam(self.loss.parameters(), lr=config.lr)
        self.generator = torch.Generator().manual_seed(config.seed + REPLAY_SEED)
        self.minibatch = max(1, math.ceil(config.batch_size / robots))
        self.updates = 0

    def update(self, batch: TensorDictBase, keep: torch.Tensor | None = None) -> list[float]:
        """Learn from a collected batch ``[T]`` (or ``[E, T]``) of env steps: GAE, then
        ``ppo_epochs`` passes of minibatches. ``keep`` (the batch's shape, bool: a
        curriculum's replayed episodes) learns from those steps only (GAE still runs over
        every step; the advantages stay in ``batch``). Returns each minibatch update's loss
        (objective + critic + entropy terms, masked means)."""
        with torch.no_grad():
            self.loss.value_estimator(
                batch,
                params=self.loss.critic_network_params,
                target_params=self.loss.target_critic_network_params,
            )
        steps = batch.reshape(-1)
        if keep is not None:
            steps = steps[keep.reshape(-1)]
            if not steps.shape[0]:
                return []
        if self.masked:
            mask = steps.get(MASK_KEY).to(torch.float32)
        else:
            mask = torch.ones(steps.shape[0], self.robots)
        # only what the loss reads from a minibatch (indexing every entry, infos and next
        # observations included, took a tenth of an update at 256 worlds)
        keys = self.loss.tensor_keys
        wanted = (OBS_KEY, ACTION_KEY, LOG_PROB_KEY, keys.advantage, keys.value_target,
                  WORLD_STATE_KEY)  # fmt: skip
        present = set(steps.keys(include_nested=True))
        steps = steps.select(*(key for key in wanted if key in present))
        losses = []
        for _ in range(self.config.ppo_epochs):
            order = torch.randperm(steps.shape[0], generator=self.generator)
            for rows in order.split(self.minibatch):
                out = self.loss(steps[rows])
                weight = mask[rows]
                total = sum(
                    _masked_mean(out.get(name), weight)
                    for name in ("loss_objective", "loss_critic", "loss_entropy")
                )
                self.optimiser.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(self.loss.parameters(), MAX_GRAD_NORM)
                self.optimiser.step()
                self.updates += 1
                losses.append(float(total.detach()))
        return losses

    def weights_finite(self) -> bool:
        return all(torch.isfinite(p).all() for p in self.loss.parameters())

    def state_dict(self) -> dict:
        """Actor, critic, optimiser, the minibatch generator and torch's global generator
        (the sampled actions), and the update count."""
        return {
            "actor": self.actor_net.state_dict(),
            "critic": self.critic_net.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            for net, key in ((self.actor_net, "actor"), (self.critic_net, "critic")):
                own = net.state_dict(keep_vars=True)  # "head.w1" is a nested module's
                for name, value in state[key].items():
                    own[name].copy_(value)  # in place: the loss shares the storage
        self.optimiser.load_state_dict(state["optimiser"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        self.updates = int(state["updates"])


def _masked_mean(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """The mean of ``values`` ``[B, n, ...]`` over the robots on the grid (``weight`` ``[B,
    n]``, 1 or 0); a scalar ``values`` is returned as it is."""
    if values.dim() == 0:
        return values
    values = values.reshape(*weight.shape, -1).mean(-1)
    return (values * weight).sum() / weight.sum().clamp_min(1.0)


__all__ = ["CRITIC_SEED", "Critic", "MAX_GRAD_NORM", "PPOLearner", "SharedActor"]
