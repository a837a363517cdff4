"""The thesis's three-phase exploration schedule (thesis section 5.1, docs/RULES.md), once.

1. fully random actions until the replay memory is full (``capacity`` stored transitions)
   or, when ``warmup_episodes`` is set, until that many episodes have ended;
2. then epsilon-greedy from ``eps_init``, epsilon multiplied by ``eps_decay`` after each
   episode that ends in phase 2;
3. down to the floor ``eps_min``.

One schedule per simulation, held as arrays over S members (a single run is a batch of one).
Plain numpy: the DQN's acting module (:mod:`trainers.exploration`) and the tabular baseline
both step it, so "memory full" is counted the same way everywhere: by stored rows, one per
env step (in a fleet, a team row holding every robot's transition).
"""

from __future__ import annotations

import math

import numpy as np


class ThesisSchedule:
    """Epsilon of S simulations.

    Args:
        members: S, the number of simulations.
        capacity: replay memory capacity in transitions (phase 1 lasts until this many).
        eps_init, eps_decay, eps_min: phases 2 and 3.
        warmup_episodes: phase 1 also ends after this many episodes (None: never).
    """

    def __init__(
        self,
        members: int,
        capacity: int,
        eps_init: float = 1.0,
        eps_decay: float = 0.995,
        eps_min: float = 0.2,
        warmup_episodes: int | None = None,
    ) -> None:
        self.capacity = int(capacity)
        self.warmup_episodes = warmup_episodes
        self.eps_decay, self.eps_min = float(eps_decay), float(eps_min)
        self.eps = np.full(members, float(eps_init), dtype=np.float64)  # (S,) phase-2 epsilon
        self.transitions = np.zeros(members, dtype=np.int64)  # (S,) stored so far
        self.episodes = np.zeros(members, dtype=np.int64)  # (S,) episodes ended so far

    @property
    def memory_full(self) -> np.ndarray:
        """(S,) bool: the simulation's memory holds ``capacity`` transitions."""
        return self.transitions >= self.capacity

    @property
    def started(self) -> np.ndarray:
        """(S,) bool: phase 1 is over (the memory is full, or the warm-up episodes ended):
        the simulation learns and its epsilon decays."""
        if self.warmup_episodes is None:
            return self.memory_full
        return self.memory_full | (self.episodes >= self.warmup_episodes)

    def epsilon(self) -> np.ndarray:
        """(S,) float64: the probability of a random action at the next step."""
        return np.where(self.started, self.eps, 1.0)

    def record(self, transitions: np.ndarray | int) -> None:
        """Count the transitions (live robots) each simulation stored at this env step."""
        self.transitions += transitions

    def end_episodes(self, ended: np.ndarray) -> None:
        """Episodes ended: ``ended`` (S,) bool (one simulation's episode ended) or ints (how
        many of a simulation's worlds ended one, when a simulation steps several). Epsilon
        decays once per episode that ended in phase 2 (the step that ends the warm-up does
        not decay it)."""
        ended = np.asarray(ended)
        count = ended.astype(np.int64)
        started = self.started
        self.episodes += count
        decayed = np.maximum(self.eps_min, self.eps * self.eps_decay**count)
        self.eps = np.where((count > 0) & started, decayed, self.eps)

    def state_dict(self) -> dict:
        return {
            "eps": self.eps.tolist(),
            "transitions": self.transitions.tolist(),
            "episodes": self.episodes.tolist(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.eps = np.array(state["eps"], dtype=np.float64)
        self.transitions = np.array(state["transitions"], dtype=np.int64)
        self.episodes = np.array(state["episodes"], dtype=np.int64)


def schedule_fit(
    episodes: int,
    buffer_size: int,
    max_steps: int,
    eps_init: float,
    eps_decay: float,
    eps_min: float,
    warmup_episodes: int | None = None,
) -> str | None:
    """Why a run of ``episodes`` does not fit its schedule, in one line naming the fields to
    scale, or None when it does. Episodes last at most ``max_steps`` env steps, so the
    random warm-up lasts at least ``buffer_size / max_steps`` episodes (or
    ``warmup_episodes``); epsilon then decays once an episode. The run does not fit when
    epsilon cannot reach twice its floor by the end, or the warm-up takes at least half the
    run."""
    warm = math.ceil(buffer_size / max_steps)
    if warmup_episodes is not None:
        warm = min(warm, warmup_episodes)
    decaying = max(episodes - warm, 0)
    final = max(eps_min, eps_init * eps_decay**decaying) if eps_decay < 1 else eps_init
    troubles = []
    if final > 2 * eps_min and final > eps_min + 0.05:
        troubles.append(f"epsilon ends at {final:.2f} or more (its floor eps_min is {eps_min:g})")
    if warm >= episodes / 2:
        troubles.append(f"the random warm-up (buffer_size = {buffer_size}) takes {warm} or more")
    if not troubles or eps_decay >= 1:
        return None
    need = warm + math.log(eps_min / eps_init) / math.log(eps_decay)
    scale = episodes / max(need, 1.0)
    return (
        f"--episodes {episodes} is short for this schedule: " + "; ".join(troubles) + ". It "
        f"fits about {need:.0f} episodes; for a shorter version of it scale eps_decay to "
        f"{eps_decay ** (1 / scale):.5f} and buffer_size to {max(1, round(buffer_size * scale))}"
        " (--eps-decay, --buffer-size)"
    )
