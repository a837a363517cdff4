"""The team learners of a fleet: TorchRL's ``QMixerLoss`` with its ``VDNMixer`` or ``QMixer``.

VDN (Sunehag et al. 2017) learns ``Q_team = sum_i Q_i(o_i, a_i)``; QMIX (Rashid et al. 2018)
mixes the robots' values through a monotonic network whose weights are computed from the
global state (``mixing_state``: "compact", every robot's pieces array and position,
"observations", every robot's whole observation, concatenated, or "world", the env's world
state under the key ``"state"``, docs/RULES.md section 6.5). Both are trained on the team
reward (the sum of the robots' rewards) with one TD target per team step; each robot still
acts on its own Q-values, so the team's greedy action is every robot's argmax.

The S members stay independent: each has its own mixer (VDN's has no parameters; QMIX's is
:class:`MemberQMixer`, one TorchRL ``QMixer`` per member initialised from the member's seed),
its own slice of the Q-network and its own minibatch. ``QMixerLoss`` averages over every
member's samples; :class:`~trainers.q_learner.Learner` multiplies by S, so each member gets
exactly the gradient of its own mean.

Robots that have left the grid contribute 0 to the team value: their Q-values are masked by
``"mask"`` (the robots that acted) at the step and by ``("next", "mask")`` (the robots that
have not reached the goal) for the target. The team transitions are made by
:func:`trainers.engines.rows.team_rows`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import QValueModule
from torchrl.modules.models.multiagent import Mixer, QMixer, VDNMixer
from torchrl.objectives import QMixerLoss, ValueEstimators

from .keys import MIXER_SEED, WORLD_STATE_KEY
from .network import QNetwork, RobotQ

#: The hypernetworks of QMixer that read the state, in the order of ``state_weight``'s columns.
STATE_LAYERS = ("w1", "b1", "final", "v1")


class MemberQMixer(Mixer):
    """S independent QMIX mixers (TorchRL's ``QMixer``, one per member) evaluated as batched
    matmuls: ``local_value`` ``[S, B, n, 1]`` and ``observation`` ``[S, B, n, D]`` (the state
    is every robot's observation, concatenated) -> the team value ``[S, B, 1]``.

    The state is each robot's observation from column ``skip`` on, concatenated (``skip`` 0:
    whole observations; the vision windows' width: each robot's pieces array and position,
    the config's ``mixing_state = "compact"``), so ``width`` is the columns kept per robot.

    With ``per_robot`` False the state is read as it comes, ``[S, B, width]`` (the world
    state, ``mixing_state = "world"``).

    Member ``i``'s weights are those of a TorchRL ``QMixer`` built under seed
    ``seeds[i] + MIXER_SEED``, stacked; ``mix`` is ``QMixer.mix`` for every member at once
    (tests/trainers/test_fleet_learners.py checks it against ``QMixer`` itself). A ModuleList
    of S ``QMixer`` modules computes the same, but ``QMixerLoss`` swaps the parameters of
    every small module in and out on each call, which made one update 20 times slower.
    """

    def __init__(
        self,
        seeds: list[int],
        robots: int,
        width: int,
        embed: int = 32,
        skip: int = 0,
        per_robot: bool = True,
    ) -> None:
        state = robots * width if per_robot else width
        super().__init__(needs_state=True, state_shape=(state,), n_agents=robots, device="cpu")
        self.embed, self.skip, self.per_robot = embed, skip, per_robot
        mixers = []
        for seed in seeds:
            with torch.random.fork_rng():
                torch.manual_seed(seed + MIXER_SEED)
                mixers.append(QMixer((state,), embed, robots, device="cpu"))
        layers = {
            "w1": lambda m: m.hyper_w_1,
            "b1": lambda m: m.hyper_b_1,
            "final": lambda m: m.hyper_w_final,
            "v1": lambda m: m.V[0],
            "v2": lambda m: m.V[2],
        }
        weights, biases = {}, {}
        for name, layer in layers.items():  # weight^T [S, in, out], bias [S, 1, out]
            weights[name] = torch.stack([layer(m).weight.detach().T for m in mixers])
            biases[name] = torch.stack([layer(m).bias.detach()[None] for m in mixers])
        # the four hypernetworks that read the state, side by side: one batched matmul
        self.state_weight = nn.Parameter(torch.cat([weights[k] for k in STATE_LAYERS], -1))
        self.state_bias = nn.Parameter(torch.cat([biases[k] for k in STATE_LAYERS], -1))
        self.v2_weight = nn.Parameter(weights["v2"].contiguous())
        self.v2_bias = nn.Parameter(biases["v2"].contiguous())

    def layer(self, name: str) -> tuple[torch.Tensor, torch.Tensor]:
        """``(weight^T [S, in, out], bias [S, 1, out])`` of hypernetwork ``name``: "w1",
        "b1", "final", "v1" (QMixer's ``hyper_w_1``, ``hyper_b_1``, ``hyper_w_final``,
        ``V[0]``) or "v2" (``V[2]``)."""
        if name == "v2":
            return self.v2_weight, self.v2_bias
        sizes = self._sizes()
        start = sum(sizes[: STATE_LAYERS.index(name)])
        width = sizes[STATE_LAYERS.index(name)]
        return (
            self.state_weight[..., start : start + width],
            self.state_bias[..., start : start + width],
        )

    def _sizes(self) -> list[int]:
        return [self.n_agents * self.embed, self.embed, self.embed, self.embed]

    def forward(self, local_value: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        if not self.per_robot:  # the world state [S, B, width]
            return super().forward(local_value, observation)
        return super().forward(local_value, observation[..., self.skip :].flatten(-2))

    def mix(self, chosen_action_value: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        flat = state.reshape(state.shape[0], -1, state.shape[-1])  # [S, B, state]
        out = torch.baddbmm(self.state_bias, flat, self.state_weight)
        out = out.reshape(*state.shape[:-1], -1)
        w1, b1, w_final, v1 = out.split(self._sizes(), dim=-1)
        w1 = w1.abs().unflatten(-1, (self.n_agents, self.embed))  # [S, B, n, E]
        # sums of products rather than matmuls of [1, n] by [n, E] per sample: the same
        # numbers up to rounding, fewer and larger operations (forward and backward)
        hidden = F.elu((chosen_action_value * w1).sum(-2) + b1)  # [S, B, E]
        relu = torch.relu(v1).reshape(state.shape[0], -1, self.embed)
        v = torch.baddbmm(self.v2_bias, relu, self.v2_weight).reshape(*state.shape[:-1], 1)
        return (hidden * w_final.abs()).sum(-1, keepdim=True) + v


def make_mixer_loss(
    config,
    net: QNetwork,
    seeds: list[int],
    robots: int,
    vision_columns: int = 0,
    state_width: int = 0,
) -> tuple[QMixerLoss, RobotQ]:
    """``QMixerLoss`` over the members' masked robot values and their mixers (``config.agent``
    "vdn" or "qmix"), TD(0) with ``config.gamma``; a target network per ``config.target``.
    ``vision_columns``: the leading columns of each observation that hold the vision
    windows, which ``mixing_state = "compact"`` leaves out of QMIX's state; ``state_width``:
    the length of the world state (``mixing_state = "world"``, rows with ``"state"``)."""
    robot_q = RobotQ(net, robots, config.agent_id)
    local = TensorDictSequential(
        TensorDictModule(robot_q, in_keys=["observation", "mask"], out_keys=["action_value"]),
        QValueModule(action_space="categorical"),
    )
    width = max(net.widths) - (robots if config.agent_id else 0)
    skip = vision_columns if config.mixing_state == "compact" else 0
    if config.agent == "qmix" and width - skip <= 0:
        raise ValueError(
            "mixing_state = 'compact': the observation has no pieces array or position"
        )
    if config.agent == "vdn":  # a sum over the robots: the same for every member
        mixer = TensorDictModule(
            VDNMixer(n_agents=robots, device="cpu"),
            in_keys=["chosen_action_value"],
            out_keys=["global_value"],
        )
    elif config.mixing_state == "world":
        if state_width <= 0:
            raise ValueError("mixing_state = 'world' needs the world state's width")
        mixer = TensorDictModule(
            MemberQMixer(seeds, robots, state_width, config.mixing_embed, per_robot=False),
            in_keys=["chosen_action_value", WORLD_STATE_KEY],
            out_keys=["global_value"],
        )
    else:
        mixer = TensorDictModule(
            MemberQMixer(seeds, robots, width - skip, config.mixing_embed, skip),
            in_keys=["chosen_action_value", "observation"],
            out_keys=["global_value"],
        )
    loss = QMixerLoss(local, mixer, delay_value=config.target != "none", action_space="categorical")
    loss.set_keys(
        action_value="action_value",
        local_value="chosen_action_value",
        global_value="global_value",
        action="action",
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
    return loss, robot_q
