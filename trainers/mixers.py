"""The team learners of a fleet: TorchRL's ``QMixerLoss`` with its ``VDNMixer`` or ``QMixer``.

VDN (Sunehag et al. 2017) learns ``Q_team = sum_i Q_i(o_i, a_i)``; QMIX (Rashid et al. 2018)
mixes the robots' values through a monotonic network whose weights are computed from the
global state (here every robot's observation, concatenated). Both are trained on the team
reward (the sum of the robots' rewards) with one TD target per team step; each robot still
acts on its own Q-values, so the team's greedy action is every robot's argmax.

The S members stay independent: each has its own mixer (``MemberMixers``, one TorchRL mixer
per member, initialised from the member's seed), its own slice of the Q-network and its own
minibatch. ``QMixerLoss`` averages over every member's samples; :class:`~trainers.learner.
Learner` multiplies by S, so each member gets exactly the gradient of its own mean.

Robots that have left the grid contribute 0 to the team value: their Q-values are masked by
``"mask"`` (the robots that acted) at the step and by ``("next", "mask")`` (the robots that
have not reached the goal) for the target. The team transitions are made by
:func:`trainers.engines.fleet_rows.team_rows`.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import QValueModule
from torchrl.modules.models.multiagent import QMixer, VDNMixer
from torchrl.objectives import QMixerLoss, ValueEstimators

from .keys import MIXER_SEED
from .network import QNetwork, RobotQ


class MemberMixers(nn.Module):
    """One TorchRL mixer per member: ``local_value`` ``[S, B, n, 1]`` and ``observation``
    ``[S, B, n, D]`` -> the team value ``[S, B, 1]``."""

    def __init__(
        self, kind: str, seeds: list[int], robots: int, width: int, embed: int = 32
    ) -> None:
        super().__init__()
        mixers = []
        for seed in seeds:
            with torch.random.fork_rng():
                torch.manual_seed(seed + MIXER_SEED)
                if kind == "vdn":
                    mixers.append(VDNMixer(n_agents=robots, device="cpu"))
                else:
                    mixers.append(QMixer((robots * width,), embed, robots, device="cpu"))
        self.mixers = nn.ModuleList(mixers)
        self.needs_state = kind == "qmix"

    def forward(self, local_value: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        state = observation.flatten(-2)  # [S, B, n * D]
        values = [
            mixer(local_value[i], state[i]) if self.needs_state else mixer(local_value[i])
            for i, mixer in enumerate(self.mixers)
        ]
        return torch.stack(values)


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
    mixer = TensorDictModule(
        MemberMixers(config.agent, seeds, robots, width, config.mixing_embed),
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
