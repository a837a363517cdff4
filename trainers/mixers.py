"""The team learners of a fleet: TorchRL's ``QMixerLoss`` with its ``VDNMixer`` or ``QMixer``.

VDN (Sunehag et al. 2017) learns ``Q_team = sum_i Q_i(o_i, a_i)``; QMIX (Rashid et al. 2018)
mixes the robots' values through a monotonic network whose weights are computed from the
global state (here every robot's observation, concatenated). Both are trained on the team
reward (the sum of the robots' rewards) with one TD target per team step; each robot still
acts on its own Q-values, so the team's greedy action is every robot's argmax.

The S members stay independent: each has its own mixer (VDN's has no parameters; QMIX's is
:class:`MemberQMixer`, one TorchRL ``QMixer`` per member initialised from the member's seed),
its own slice of the Q-network and its own minibatch. ``QMixerLoss`` averages over every
member's samples; :class:`~trainers.learner.Learner` multiplies by S, so each member gets
exactly the gradient of its own mean.

Robots that have left the grid contribute 0 to the team value: their Q-values are masked by
``"mask"`` (the robots that acted) at the step and by ``("next", "mask")`` (the robots that
have not reached the goal) for the target. The team transitions are made by
:func:`trainers.engines.fleet_rows.team_rows`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import QValueModule
from torchrl.modules.models.multiagent import Mixer, QMixer, VDNMixer
from torchrl.objectives import QMixerLoss, ValueEstimators

from .keys import MIXER_SEED
from .network import QNetwork, RobotQ


class MemberQMixer(Mixer):
    """S independent QMIX mixers (TorchRL's ``QMixer``, one per member) evaluated as batched
    matmuls: ``local_value`` ``[S, B, n, 1]`` and ``observation`` ``[S, B, n, D]`` (the state
    is every robot's observation, concatenated) -> the team value ``[S, B, 1]``.

    Member ``i``'s weights are those of a TorchRL ``QMixer`` built under seed
    ``seeds[i] + MIXER_SEED``, stacked; ``mix`` is ``QMixer.mix`` for every member at once
    (tests/trainers/test_fleet_learners.py checks it against ``QMixer`` itself). A ModuleList
    of S ``QMixer`` modules computes the same, but ``QMixerLoss`` swaps the parameters of
    every small module in and out on each call, which made one update 20 times slower.
    """

    def __init__(self, seeds: list[int], robots: int, width: int, embed: int = 32) -> None:
        state = robots * width
        super().__init__(needs_state=True, state_shape=(state,), n_agents=robots, device="cpu")
        self.embed = embed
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
        for name, layer in layers.items():  # weight^T [S, in, out], bias [S, 1, out]
            weight = torch.stack([layer(m).weight.detach().T for m in mixers])
            bias = torch.stack([layer(m).bias.detach()[None] for m in mixers])
            self.register_parameter(f"{name}_weight", nn.Parameter(weight.contiguous()))
            self.register_parameter(f"{name}_bias", nn.Parameter(bias.contiguous()))

    def forward(self, local_value: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        return super().forward(local_value, observation.flatten(-2))

    def _linear(self, name: str, x: torch.Tensor) -> torch.Tensor:
        weight, bias = getattr(self, f"{name}_weight"), getattr(self, f"{name}_bias")
        flat = x.reshape(x.shape[0], -1, x.shape[-1])
        return torch.baddbmm(bias, flat, weight).reshape(*x.shape[:-1], -1)

    def mix(self, chosen_action_value: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        q = chosen_action_value.squeeze(-1).unsqueeze(-2)  # [S, B, 1, n]
        w1 = self._linear("w1", state).abs().unflatten(-1, (self.n_agents, self.embed))
        b1 = self._linear("b1", state).unsqueeze(-2)  # [S, B, 1, E]
        hidden = F.elu(q @ w1 + b1)  # [S, B, 1, E]
        w_final = self._linear("final", state).abs().unsqueeze(-1)  # [S, B, E, 1]
        v = self._linear("v2", torch.relu(self._linear("v1", state)))  # [S, B, 1]
        return (hidden @ w_final).squeeze(-1) + v


def make_mixer_loss(
    config, net: QNetwork, seeds: list[int], robots: int
) -> tuple[QMixerLoss, RobotQ]:
    """``QMixerLoss`` over the members' masked robot values and their mixers (``config.agent``
    "vdn" or "qmix"), TD(0) with ``config.gamma``; a target network per ``config.target``."""
    robot_q = RobotQ(net, robots, config.agent_id)
    local = TensorDictSequential(
        TensorDictModule(robot_q, in_keys=["observation", "mask"], out_keys=["action_value"]),
        QValueModule(action_space="categorical"),
    )
    width = max(net.widths) - (robots if config.agent_id else 0)
    if config.agent == "vdn":  # a sum over the robots: the same for every member
        mixer = TensorDictModule(
            VDNMixer(n_agents=robots, device="cpu"),
            in_keys=["chosen_action_value"],
            out_keys=["global_value"],
        )
    else:
        mixer = TensorDictModule(
            MemberQMixer(seeds, robots, width, config.mixing_embed),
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
