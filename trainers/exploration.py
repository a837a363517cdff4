"""The thesis's three-phase exploration as a TorchRL module.

TorchRL's ``EGreedyModule`` anneals linearly per frame; the thesis (section 5.1) is different:

1. fully random actions until the replay memory is full;
2. then epsilon-greedy from ``eps_init``, epsilon multiplied by ``eps_decay`` after each episode
   that ends with the memory full;
3. down to the floor ``eps_min``.

The module sits after the Q-value module in the policy. It learns of a new episode from the
env's ``steps`` info (0 on the first step of an episode), so the schedule is exact whatever the
collector's batch size. It writes the epsilon it used under ``"epsilon"`` so the training loop
can log it per episode. Its counters and random generator are part of its state for
checkpoints. Under ``ExplorationType.DETERMINISTIC`` it does nothing.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

GROUP = "robot"
ACTION_KEY = (GROUP, "action")
STEPS_KEY = (GROUP, "info", "steps")
MASK_KEY = (GROUP, "mask")
EPSILON_KEY = "epsilon"


class ThesisEpsilonGreedy(TensorDictModuleBase):
    """Three-phase epsilon-greedy over ``("robot", "action")`` of shape ``[n_robots]``.

    Args:
        n_actions: size of the discrete action space (4).
        capacity: replay memory capacity in transitions (phase 1 lasts until this many).
        eps_init, eps_decay, eps_min: the phase 2 and 3 schedule.
        seed: seed of the module's own random generator.
        use_mask: count only live robots (``("robot", "mask")``) as transitions.
    """

    def __init__(
        self,
        n_actions: int,
        capacity: int,
        eps_init: float = 1.0,
        eps_decay: float = 0.995,
        eps_min: float = 0.2,
        seed: int = 0,
        use_mask: bool = False,
    ) -> None:
        super().__init__()
        self.in_keys = [ACTION_KEY, STEPS_KEY] + ([MASK_KEY] if use_mask else [])
        self.out_keys = [ACTION_KEY, EPSILON_KEY]
        self.n_actions = n_actions
        self.capacity = capacity
        self.eps_decay = eps_decay
        self.eps_min = eps_min
        self.use_mask = use_mask
        self.register_buffer("eps", torch.tensor(float(eps_init), dtype=torch.float64))
        self.register_buffer("transitions", torch.tensor(0, dtype=torch.int64))
        self.register_buffer("episodes", torch.tensor(0, dtype=torch.int64))
        self.register_buffer("calls", torch.tensor(0, dtype=torch.int64))
        self.generator = torch.Generator().manual_seed(seed)

    @property
    def memory_full(self) -> bool:
        return int(self.transitions) >= self.capacity

    def current_epsilon(self) -> float:
        """The probability of a random action at the next step."""
        return float(self.eps) if self.memory_full else 1.0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        first_step = tensordict.get(STEPS_KEY) == 0  # finished robots read 0 too: mask them
        if self.use_mask:
            first_step = first_step & tensordict.get(MASK_KEY).reshape(first_step.shape)
        if int(self.calls) > 0 and bool(first_step.any()):
            self.episodes += 1  # the previous episode has ended
            if self.memory_full:
                self.eps.fill_(max(self.eps_min, float(self.eps) * self.eps_decay))
        epsilon = self.current_epsilon()
        action = tensordict.get(ACTION_KEY)
        explore = torch.rand(action.shape, generator=self.generator) < epsilon
        random = torch.randint(self.n_actions, action.shape, generator=self.generator)
        tensordict.set(ACTION_KEY, torch.where(explore, random, action))
        tensordict.set(EPSILON_KEY, torch.full(tensordict.shape + (1,), epsilon))
        alive = tensordict.get(MASK_KEY).sum() if self.use_mask else action.numel()
        self.transitions += int(alive)
        self.calls += 1
        return tensordict

    def extra_state(self) -> dict:
        """Counters and the generator state, as tensors (for ``weights_only`` loading)."""
        return {
            "generator": self.generator.get_state(),
            **{k: v.clone() for k, v in self.state_dict().items()},
        }

    def load_extra_state(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
        self.load_state_dict({k: v for k, v in state.items() if k != "generator"})
