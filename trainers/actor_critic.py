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
``s + CRITIC_SEED``, minibatch order from ``s + REPLAY_SEED``, the sampled actions from
``s + EXPLORATION_SEED`` (:class:`MemberCategorical`; each generator kept in the checkpoint).

One learner serves S simulations (``seeds``; the batched engine's batch,
:mod:`trainers.engines.actor_critic_parts`): the actor and critic are networks of S members
(every parameter ``[S, ...]``), the batch's rows member-major; each member draws its own
minibatches of its own steps, and its loss is its own mean, its gradient clipped to its own
norm, so Adam (elementwise) moves each member as its run alone would, up to the float
rounding of batched matmuls. S = 1 is one run, computed as before.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, PPOLoss, ValueEstimators

from warehouse import n_actions

from .config import TrainConfig
from .keys import (
    EXPLORATION_SEED,
    GROUP,
    MASK_KEY,
    NETWORK_SEED,
    OBS_KEY,
    REPLAY_SEED,
    WORLD_STATE_KEY,
)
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


def by_member(x: torch.Tensor, members: int, keep: int) -> torch.Tensor:
    """``x`` ``[B, ..., *tail]`` (B member-major: S members' rows one block after the other)
    as ``[S, rest, *tail]``, the last ``keep`` dimensions kept: what an S-member network reads."""
    return x.reshape(members, -1, *x.shape[x.dim() - keep :])


#: ``ClipPPOLoss`` without its explained-variance diagnostic, which nothing reads (two variance
#: reductions a minibatch); TorchRL releases before the switch (on ``PPOLoss``, which
#: ``ClipPPOLoss`` passes its other keywords to) always compute it.
_QUIET_LOSS = (
    {"log_explained_variance": False}
    if "log_explained_variance" in inspect.signature(PPOLoss).parameters
    else {}
)


class SharedActor(nn.Module):
    """Every robot's logits from its own observation: ``[..., n, D]`` -> ``[..., n, A]``; the
    leading dimensions member-major over the network's S members (S = 1: any)."""

    def __init__(self, net: QNetwork, robots: int, agent_id: bool) -> None:
        super().__init__()
        self.robot_q = RobotQ(net, robots, agent_id)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        members = self.robot_q.net.members
        return self.robot_q(by_member(obs, members, 2)).reshape(*obs.shape[:-1], -1)


ONE_SAMPLE = torch.Size()


class MemberCategorical(torch.distributions.Categorical):
    """TorchRL's categorical policy whose samples come from each member's own generator
    (``generators``, set on a subclass per learner): the rows of the batch member-major, so
    a member of a batch samples what its run alone samples (``torch.multinomial`` as
    ``Categorical.sample`` calls it)."""

    generators: list[torch.Generator] = []

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """The most probable action (greedy play), as TorchRL reads a categorical's."""
        return self.mode

    def sample(self, sample_shape: torch.Size = ONE_SAMPLE) -> torch.Tensor:
        if sample_shape != ONE_SAMPLE:
            raise ValueError("the actor samples one action per robot and world")
        probs = self.probs.reshape(len(self.generators), -1, self._num_events)
        with torch.no_grad():
            parts = [
                torch.multinomial(p, 1, True, generator=g).T
                for p, g in zip(probs, self.generators, strict=True)
            ]
        return torch.cat(parts, dim=-1).reshape(self._extended_shape(sample_shape))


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
            return self.per_robot(by_member(obs, self.net.members, 2)).reshape(*obs.shape[:-1], 1)
        if self.central == "world":
            team = state
        elif self.central == "compact":
            team = obs[..., self.skip :].flatten(-2)
        else:
            team = obs.flatten(-2)
        value = self.net(by_member(team, self.net.members, 1)).reshape(*team.shape[:-1], 1, 1)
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
        seeds: list[int] | None = None,
    ) -> None:
        self.config, self.robots, self.masked = config, robots, masked
        seeds = [config.seed] if seeds is None else list(seeds)
        self.members = len(seeds)
        ids = robot_ids(config.agent_id, robots)
        shape = (config.hidden, n_actions(config.collect), config.hidden_layers, config.activation)
        # the MLP, or (network = "cnn", the agnostic view) the CNN before it: the Q-network
        # of the same settings, its outputs the logits
        self.actor_net = make_q_network(
            config, [width + ids] * self.members, [s + NETWORK_SEED for s in seeds], shape[1],
            robots=robots,
        )  # fmt: skip
        central = None if config.agent == "ippo" else config.mixing_state
        critic_width = {
            None: width + ids,
            "observations": robots * width,
            "compact": robots * (width - vision_columns),
            "world": state_width,
        }[central]
        hidden, _, layers, activation = shape
        critic_seeds = [s + CRITIC_SEED for s in seeds]
        if central is None:  # each robot's value of its own observation: the actor's network
            self.critic_net = make_q_network(
                config, [critic_width] * self.members, critic_seeds, 1, robots=robots
            )
        else:  # a team state is no view: an MLP
            self.critic_net = QNetwork(
                [critic_width] * self.members, critic_seeds, hidden, 1, layers, activation
            )
        #: each member's generator of its sampled actions (``s + EXPLORATION_SEED``)
        self.samplers = [torch.Generator().manual_seed(s + EXPLORATION_SEED) for s in seeds]
        actor = TensorDictModule(
            SharedActor(self.actor_net, robots, ids > 0), in_keys=[OBS_KEY], out_keys=[LOGITS_KEY]
        )
        self.policy = ProbabilisticActor(
            actor,
            in_keys={"logits": LOGITS_KEY},
            out_keys=[ACTION_KEY],
            distribution_class=type(
                "MemberCategorical", (MemberCategorical,), {"generators": self.samplers}
            ),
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
            **_QUIET_LOSS,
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
        #: each member's generator of its minibatch order (``s + REPLAY_SEED``)
        self.generators = [torch.Generator().manual_seed(s + REPLAY_SEED) for s in seeds]
        self.minibatch = max(1, math.ceil(config.batch_size / robots))
        self.updates = 0
        self.track_values = False  # the batched engine's switch for learning scalars
        self.last_stats: dict = {}  # none: the learning scalars are the Q-learners'

    def update(
        self,
        batch: TensorDictBase,
        keep: torch.Tensor | None = None,
        learning: torch.Tensor | None = None,
    ) -> np.ndarray:
        """Learn from a collected batch ``[T]`` (or ``[B, T]``, B = S x E worlds,
        member-major) of env steps: GAE, then ``ppo_epochs`` passes of minibatches, each
        member its own minibatch of its own steps in its own order, in one loss call.
        ``keep`` (the batch's shape, bool; one member: a curriculum's replayed episodes)
        learns from those steps only (GAE still runs over every step; the advantages stay
        in ``batch``); ``learning`` (S,) bool: the members whose loss counts (None: all; the
        others' gradients are zero, the engine has kept their finished weights). Returns
        each minibatch update's loss per member ``(U, S)`` float32 (objective + critic +
        entropy terms, masked means)."""
        with torch.no_grad():
            self.loss.value_estimator(
                batch,
                params=self.loss.critic_network_params,
                target_params=self.loss.target_critic_network_params,
            )
        members = self.members
        steps = batch.reshape(-1)  # member-major: each member's rows one block
        if keep is not None:
            if members > 1:
                raise ValueError("a curriculum's kept steps serve one member")
            steps = steps[keep.reshape(-1)]
            if not steps.shape[0]:
                return np.zeros((0, members), np.float32)
        rows_each = steps.shape[0] // members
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
            orders = [
                (torch.randperm(rows_each, generator=g) + k * rows_each).split(self.minibatch)
                for k, g in enumerate(self.generators)
            ]
            for parts in zip(*orders, strict=True):
                rows = parts[0] if members == 1 else torch.cat(parts)
                out = self.loss(steps[rows])
                weight = mask[rows].reshape(members, -1, self.robots)
                each = sum(
                    _masked_means(out.get(name), weight)
                    for name in ("loss_objective", "loss_critic", "loss_entropy")
                )
                total = each.sum() if learning is None else each[learning].sum()
                self.optimiser.zero_grad()
                total.backward()
                self._clip_gradients()
                self.optimiser.step()
                self.updates += 1
                losses.append(each.detach())
        if not losses:
            return np.zeros((0, members), np.float32)
        return torch.stack(losses).numpy()

    def _clip_gradients(self) -> None:
        """Each member's gradients clipped to norm :data:`MAX_GRAD_NORM` (its own norm over
        its slice ``[k, ...]`` of every parameter; one member: ``clip_grad_norm_``)."""
        parameters = [p for p in self.loss.parameters() if p.grad is not None]
        if self.members == 1:
            nn.utils.clip_grad_norm_(parameters, MAX_GRAD_NORM)
            return
        grads = [p.grad for p in parameters]
        norms = torch.stack(
            [torch.linalg.vector_norm(g.reshape(self.members, -1), dim=1) for g in grads], 1
        )
        total = torch.linalg.vector_norm(norms, dim=1)
        scale = (MAX_GRAD_NORM / (total + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(scale.reshape(-1, *[1] * (g.dim() - 1)))

    def weights_finite(self) -> bool:
        return all(torch.isfinite(p).all() for p in self.loss.parameters())

    def sampling_state(self) -> list[torch.Tensor]:
        """Each member's generator of sampled actions (a collector's probe of the policy
        draws from them: the engines undo it)."""
        return [g.get_state() for g in self.samplers]

    def load_sampling_state(self, states: list[torch.Tensor]) -> None:
        for g, state in zip(self.samplers, states, strict=True):
            g.set_state(state)

    def state_dict(self) -> dict:
        """Actor, critic, optimiser, each member's minibatch generator (``generators``) and
        sampling generator (``samplers``), and the update count."""
        return {
            "actor": self.actor_net.state_dict(),
            "critic": self.critic_net.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "generators": [g.get_state() for g in self.generators],
            "samplers": self.sampling_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            for net, key in ((self.actor_net, "actor"), (self.critic_net, "critic")):
                own = net.state_dict(keep_vars=True)  # "head.w1" is a nested module's
                for name, value in state[key].items():
                    own[name].copy_(value)  # in place: the loss shares the storage
        self.optimiser.load_state_dict(state["optimiser"])
        for g, generator_state in zip(self.generators, state["generators"], strict=True):
            g.set_state(generator_state)
        self.load_sampling_state(state["samplers"])
        self.updates = int(state["updates"])


def _masked_means(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Each member's mean ``[S]`` of ``values`` ``[S * B, n, ...]`` (member-major) over its
    robots on the grid (``weight`` ``[S, B, n]``, 1 or 0); a scalar ``values`` counts for
    every member."""
    if values.dim() == 0:
        return values.expand(weight.shape[0])
    values = values.reshape(*weight.shape, -1).mean(-1)
    return (values * weight).sum((1, 2)) / weight.sum((1, 2)).clamp_min(1.0)


__all__ = [
    "CRITIC_SEED",
    "Critic",
    "MAX_GRAD_NORM",
    "MemberCategorical",
    "PPOLearner",
    "SharedActor",
]
