"""The one DQN learner of every engine: loss, target updater, optimiser, update step, state.

``Learner`` wraps the members' :class:`~trainers.network.QNetwork` in TorchRL's ``DQNLoss``
(MSE, TD(0) with the config's gamma; ``reduction="none"`` so that each simulation's loss is the
mean over its own minibatch), an optional ``HardUpdate`` / ``SoftUpdate`` target network and
one fused Adam over all members. One update draws a minibatch ``[S, B]`` per simulation from
the per-simulation memory and steps the sum of the members' mean losses: every member gets
exactly its own gradient, and Adam's per-parameter update keeps members independent. One run
is a batch of one, so the single-run engine and the batched engine compute identical numbers.

A fleet's memory holds team rows (one per env step, every robot's entries; see
:func:`trainers.engines.rows.team_rows`); a minibatch of ``batch_size`` transitions is
``ceil(batch_size / n)`` team rows, so an update sees as many robot transitions as the
thesis's, and the memory of ``buffer_size`` transitions is ``ceil(buffer_size / n)`` rows.
Agent "dqn" learns from each robot's own transition in them (independent learners sharing
the network; robots that did not act are masked out of each member's mean); "vdn" and
"qmix" learn the team value with TorchRL's ``QMixerLoss`` (:mod:`trainers.mixers`).

``updates_due`` is the thesis's "no learning until the memory is full" rule for every engine:
``updates_per_step`` updates for each env step after which the memory was full.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.modules import QValueModule
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate, ValueEstimators

from .config import TrainConfig
from .network import QNetwork, with_robot_ids

#: The entries of a one-robot team row the "robot" mode reads (:func:`robot_transitions`).
ROBOT_ROW_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "robot_reward"),
    ("next", "robot_done"),
    ("next", "robot_terminated"),
)


class NonFiniteLoss(ArithmeticError):
    """A loss or a weight that is NaN or infinite."""


def make_value_network(net: QNetwork) -> TensorDictSequential:
    """``observation`` ``[S, B, D]`` -> ``action_value`` ``[S, B, 4]`` and the greedy
    ``action``: the Q-value actor ``DQNLoss`` evaluates."""
    return TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical"),
    )


def make_loss(
    config: TrainConfig, value_network: TensorDictSequential
) -> tuple[DQNLoss, HardUpdate | SoftUpdate | None]:
    """``DQNLoss`` (MSE per sample, TD(0) with ``config.gamma``, Double DQN if asked) and its
    target updater: None for ``target = "none"`` (the thesis), else hard or soft."""
    loss = DQNLoss(
        value_network,
        loss_function="l2",
        delay_value=config.target != "none",
        double_dqn=config.double,
        action_space="categorical",
        reduction="none",
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
    return loss, make_target_updater(config, loss)


def make_target_updater(config: TrainConfig, loss) -> HardUpdate | SoftUpdate | None:
    """The target updater of ``config.target``: None ("none", the thesis), hard or soft."""
    if config.target == "hard":
        return HardUpdate(loss, value_network_update_interval=config.target_interval)
    if config.target == "soft":
        return SoftUpdate(loss, tau=config.tau)
    return None


def robot_transitions(rows: TensorDictBase, agent_id: bool) -> tuple[TensorDict, torch.Tensor]:
    """Each robot's own transition in team rows ``[S, B]``, as flat DQN transitions
    ``[S, B * n]``, and ``[S, B * n]`` bool: the robots that acted (the others are padding),
    or None for rows without a mask (one robot, acting at every step)."""
    members = rows.shape[0]
    nxt = rows.get("next")
    ids = rows.get("action").shape[-1] if agent_id else 0

    def flat(value: torch.Tensor, trailing: int) -> torch.Tensor:
        return value.reshape(members, -1, *value.shape[value.dim() - trailing :])

    entries = TensorDict(
        {
            "observation": flat(with_robot_ids(rows.get("observation"), ids), 1),
            "action": flat(rows.get("action"), 0),
            "next": {
                "observation": flat(with_robot_ids(nxt.get("observation"), ids), 1),
                "reward": flat(nxt.get("robot_reward"), 1),
                "done": flat(nxt.get("robot_done"), 1),
                "terminated": flat(nxt.get("robot_terminated"), 1),
            },
        },
        batch_size=[members, rows.get("action").numel() // members],
    )
    mask = rows.get("mask", None)
    return entries, None if mask is None else flat(mask, 0)


def team_rows_for(transitions: int, robots: int) -> int:
    """Team rows that hold ``transitions`` robot transitions: ceil(transitions / n)."""
    return -(-transitions // robots)


def memory_rows(config: TrainConfig, robots: int) -> int:
    """The memory's capacity in rows: ``buffer_size`` counts robot transitions, as in the
    thesis; a fleet's team row holds ``robots`` of them (ceil(buffer_size / robots) rows)."""
    return team_rows_for(config.buffer_size, robots)


def updates_due(stored_before: int, added: torch.Tensor, capacity: int, per_step: int) -> int:
    """Updates to run after a collector batch: ``per_step`` for each env step after which the
    memory held ``capacity`` transitions.

    Args:
        stored_before: transitions a member had stored before the batch.
        added: ``[T]`` transitions a member stored at each env step of the batch.
    """
    stored = stored_before + torch.cumsum(added, 0)
    return int((stored >= capacity).sum()) * per_step


class Learner:
    """The DQN update of S members of ``robots`` robots each (see the module doc);
    ``seeds`` (one per member) seed the QMIX mixers; ``vision_columns``: the leading columns of
    each robot's observation that hold its vision windows (QMIX's compact state skips them);
    ``state_width``: the world state's length (QMIX's ``mixing_state = "world"``)."""

    def __init__(
        self,
        config: TrainConfig,
        net: QNetwork,
        robots: int = 1,
        seeds: list[int] | None = None,
        vision_columns: int = 0,
        state_width: int = 0,
    ) -> None:
        self.config = config
        self.net = net
        self.robots = robots
        #: Rows per minibatch: ``batch_size`` counts robot transitions, as in the thesis; a
        #: fleet's team row holds n of them, so a minibatch has ceil(batch_size / n) rows.
        self.rows_per_minibatch = team_rows_for(config.batch_size, robots)
        #: The memory's capacity in rows, likewise ceil(buffer_size / n).
        self.capacity_rows = memory_rows(config, robots)
        #: "robot" (one robot: its transition in each row), "independent" (a fleet's robots,
        #: each on its own transition) or "team" (VDN / QMIX on the team transition)
        self.mode = "robot" if robots == 1 and config.agent == "dqn" else "independent"
        #: The team-row entries the loss reads, which the memory keeps (None: all of them).
        #: One robot's rows need no masks or team flags: the memory of a one-robot run holds
        #: the six entries of a plain DQN transition.
        self.row_keys: tuple | None = ROBOT_ROW_KEYS if self.mode == "robot" else None
        if config.agent in ("vdn", "qmix"):
            from .mixers import make_mixer_loss

            self.mode = "team"
            seeds = list(range(net.members)) if seeds is None else seeds
            self.loss, self.robot_q = make_mixer_loss(
                config, net, seeds, robots, vision_columns, state_width
            )
            self.target_updater = make_target_updater(config, self.loss)
        else:
            self.value_network = make_value_network(net)
            self.loss, self.target_updater = make_loss(config, self.value_network)
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=config.lr, fused=True)
        self.updates = 0
        #: Also measure the mean Q-value of the sampled actions and the mean |TD error| of
        #: each update (for TensorBoard); ``last_stats`` then holds the last call's means.
        self.track_values = False
        self.last_stats: dict[str, torch.Tensor] = {}

    def updates_due(self, stored_before: int, added: torch.Tensor) -> int:
        return updates_due(stored_before, added, self.capacity_rows, self.config.updates_per_step)

    def update(self, memory, n_updates: int, learning: torch.Tensor | None = None) -> torch.Tensor:
        """Run ``n_updates`` updates on minibatches drawn together from ``memory`` (one
        sampling call: independent uniform draws, exactly as if drawn one by one, since
        nothing is stored in between). ``learning`` ``[S]`` bool masks members that no longer
        learn. Returns each update's per-member loss, ``[n_updates, S]`` float32.

        Raises :class:`NonFiniteLoss` naming the members whose loss is NaN or infinite."""
        members = self.net.members
        if n_updates == 0:
            self.last_stats = {}
            return torch.zeros(0, members)
        batch_size = self.rows_per_minibatch
        draws = memory.sample(batch_size * n_updates)  # [S, n * B]
        losses, values, errors = [], [], []
        for minibatch in draws.split(batch_size, dim=1):
            per_member, objective, chosen, error = self._loss(minibatch, learning)
            if self.track_values:
                values.append(chosen)
                errors.append(error)
            finite = torch.isfinite(per_member)
            if learning is not None:
                finite |= ~learning
            if not bool(finite.all()):
                bad = torch.nonzero(~finite).flatten().tolist()
                raise NonFiniteLoss(f"non-finite loss in simulation(s) {bad}")
            self.optimizer.zero_grad(set_to_none=True)
            objective.backward()
            self.optimizer.step()
            if self.target_updater is not None:
                self.target_updater.step()
            losses.append(per_member.detach())
        self.updates += n_updates
        losses = torch.stack(losses)
        if self.track_values:
            self.last_stats = {
                "loss": losses.mean(dim=0),
                "mean_q": torch.stack(values).mean(dim=0),
                "td_error": torch.stack(errors).mean(dim=0),
            }
        return losses

    def _loss(self, minibatch: TensorDictBase, learning: torch.Tensor | None):
        """``(per_member [S], objective, mean Q [S], mean |TD error| [S])`` of one minibatch
        ``[S, B]``; the objective's gradient is each learning member's own mean loss. The
        last two only when ``track_values``."""
        members = self.net.members
        chosen = error = None
        if self.mode == "team":
            objective = self.loss(minibatch)["loss"] * members  # QMixerLoss: mean over all
            squared = minibatch.get("td_error").reshape(members, -1)  # (y - Q_team)^2
            per_member = squared.mean(dim=1)
            if self.track_values:
                with torch.no_grad():
                    q = self.robot_q(minibatch.get("observation"), minibatch.get("mask"))
                    taken = q.gather(-1, minibatch.get("action").unsqueeze(-1)).sum(dim=-2)
                    chosen = taken.reshape(members, -1).mean(dim=1)
                    error = squared.sqrt().mean(dim=1)
            return per_member, objective, chosen, error
        agent_id = self.config.agent_id and self.mode == "independent"
        transitions, acted = robot_transitions(minibatch, agent_id)
        per_sample = self.loss(transitions)["loss"].reshape(members, -1)
        if acted is None:
            per_member = per_sample.mean(dim=1)
        else:
            weight = acted.to(per_sample.dtype)
            per_member = (per_sample * weight).sum(dim=1) / weight.sum(dim=1).clamp(min=1)
        if self.track_values:
            with torch.no_grad():
                q = self.net(transitions.get("observation"))
                taken = q.gather(-1, transitions.get("action").unsqueeze(-1)).reshape(members, -1)
                td = transitions.get("td_error").reshape(members, -1).sqrt()  # DQNLoss: (y-Q)^2
                if acted is None:
                    chosen, error = taken.mean(dim=1), td.mean(dim=1)
                else:
                    count = acted.sum(dim=1).clamp(min=1)
                    chosen = (taken * acted).sum(dim=1) / count
                    error = (td * acted).sum(dim=1) / count
        if learning is not None:
            per_member = torch.where(learning, per_member, torch.zeros_like(per_member))
        return per_member, per_member.sum(), chosen, error

    def weights_finite(self) -> bool:
        return all(bool(torch.isfinite(p).all()) for p in self.net.parameters())

    def state_dict(self) -> dict:
        """Network, loss (target parameters), optimiser, target counter, update count."""
        return {
            "network": self.net.state_dict(),
            "loss": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "target_counter": int(getattr(self.target_updater, "counter", 0)),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        if any(key.endswith("w1_weight") for key in state["loss"]):
            from .runs.checkpoint import CheckpointError

            raise CheckpointError(
                "the checkpoint holds QMIX's mixer in the layout before mixing_state (one "
                "parameter per hypernetwork); it cannot be resumed by this version (its "
                "weights still evaluate)"
            )
        self.net.load_state_dict(state["network"])
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.target_updater is not None:
            self.target_updater.counter = int(state["target_counter"])
        self.updates = int(state["updates"])
