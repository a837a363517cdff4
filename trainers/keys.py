"""Names shared by every engine: TensorDict keys and the offsets of a simulation's seeds.

A simulation with seed ``s`` draws its network weights from ``s + NETWORK_SEED``, its
exploration from ``s + EXPLORATION_SEED``, its minibatches from ``s + REPLAY_SEED`` (and a
QMIX mixer from ``s + MIXER_SEED``), each
from its own ``torch.Generator``, whatever engine runs it and whatever else runs beside it.
"""

from __future__ import annotations

#: The PettingZoo group of the robots (TorchRL's ``PettingZooWrapper`` names it after the
#: agents ``robot_0 ..``).
GROUP = "robot"
OBS_KEY = (GROUP, "observation")
ACTION_KEY = (GROUP, "action")
ACTION_VALUE_KEY = (GROUP, "action_value")
STEPS_KEY = (GROUP, "info", "steps")
CARRYING_KEY = (GROUP, "info", "carrying")
MASK_KEY = (GROUP, "mask")
#: The world's state (docs/RULES.md section 6.5) at the root, float32 ``[..., D_state]``: what
#: TorchRL's ``PettingZooWrapper(return_state=True)`` and ``BatchedEnv(world_state=True)``
#: write, and QMIX's mixer reads with ``mixing_state = "world"``.
WORLD_STATE_KEY = "state"
#: Written by the acting policy: the epsilon it used at each step, float32 ``[..., 1]``.
EPSILON_KEY = "epsilon"

#: The keys of a stored transition (flat, the layout ``DQNLoss`` reads by default).
TRANSITION_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)

NETWORK_SEED = 0
EXPLORATION_SEED = 1
REPLAY_SEED = 2
#: QMIX's mixer of a member, from ``s + MIXER_SEED``.
MIXER_SEED = 3
#: The layouts a many-maps run's worlds play (and its pieces' moves), from ``s + LAYOUT_SEED``.
LAYOUT_SEED = 4
