"""A curriculum over a layout source's training levels: Prioritised Level Replay, robust form.

``curriculum = "plr"`` (``TrainConfig``) replaces the uniform draw of
:class:`~trainers.engines.levels.LevelDraws` with Robust PLR (Jiang, Dennis, Parker-Holder,
Foerster, Grefenstette and Rocktäschel, "Replay-Guided Adversarial Environment Design", 2021):

- Each new episode is, with probability ``plr_replay`` (once a level has a score), a
  **replay** of a level played before, else a **new** level: the next one of the pool (a
  generator spec without ``:n``) or an unplayed one drawn uniformly (a fixed set of training
  levels; once every level has been played, every episode is a replay).
- **Only replays are trained on** (``plr_robust = false``: every episode is, PLR's first
  form, Jiang, Grefenstette and Rocktäschel, "Prioritized Level Replay", 2021). A new
  level's episode is played by the acting policy and scored; its transitions are not
  stored (DQN) or are masked out of the loss (PPO). The env writes which episode is which
  into every step (:data:`TRAINED_KEY`) and the level played (:data:`LEVEL_KEY`), so the
  learner filters the batch it is given.
- A replay is drawn from the scored levels with probability ``(1 - plr_staleness) P_S +
  plr_staleness P_C``: ``P_S`` ranks the scores, ``(1 / rank)^(1 / plr_temperature)``
  normalised (the highest score rank 1; ties by level order), and ``P_C`` is each level's
  staleness, the episodes started since it was last started, normalised.
- Scores (``plr_score``): ``"value_loss"``, the positive value loss, the mean over an
  episode's steps of ``max(A_t, 0)`` (PPO: the GAE advantage the update uses; DQN: the
  one-step TD error ``r + gamma max_a Q(s', a) - Q(s, a)`` of the online network before the
  update, cut at terminal steps), kept for the level's latest episode; or
  ``"learnability"``, ``p (1 - p)`` with ``p`` the share of the level's episodes that
  delivered every piece (Laplace-smoothed: ``(wins + 1) / (plays + 2)``).

Every level comes from the pool of the training split (``LevelDraws``), so validation and
test levels are never drawn; the whole state (scores, counts, staleness clock, each world's
current level and kind, the episode accumulators, the random stream) is in the checkpoint,
so a resumed run draws exactly what the uninterrupted run drew.
"""

from __future__ import annotations

import numpy as np
import torch

from warehouse.layouts import LayoutSource

from ..config import CURRICULA, PLR_SCORES
from .levels import LevelDraws

#: Root keys of every step of a curriculum run: the pool index of the level the step's
#: episode plays (int64 ``[W]``) and whether that episode is a replay, trained on (bool ``[W]``).
LEVEL_KEY = "level"
TRAINED_KEY = "level_trained"


class PrioritisedLevels(LevelDraws):
    """Robust PLR over the pool of :class:`LevelDraws` (see the module doc); ``worlds`` the
    W worlds stepping together, ``replay``, ``staleness``, ``temperature``, ``score`` and
    ``robust`` the ``plr_*`` settings (``robust=False``: PLR's first form, every episode
    trained on)."""

    def __init__(
        self,
        source: LayoutSource,
        worlds: int,
        episodes: int,
        seed: int,
        replay: float = 0.5,
        staleness: float = 0.3,
        temperature: float = 0.3,
        score: str = "value_loss",
        robust: bool = True,
    ) -> None:
        super().__init__(source, worlds, episodes, seed)
        self.replay, self.staleness, self.temperature = replay, staleness, temperature
        self.robust = bool(robust)
        self.score_kind = score
        pool = len(self.layouts)
        self.scored = np.zeros(pool, dtype=bool)  # (L,) a score exists: replayable
        self.played = np.zeros(pool, dtype=bool)  # (L,) started at least once
        self.scores = np.zeros(pool)  # (L,) float64
        self.last = np.zeros(pool, dtype=np.int64)  # (L,) clock when last started
        self.plays = np.zeros(pool, dtype=np.int64)  # (L,) episodes ended on the level
        self.wins = np.zeros(pool, dtype=np.int64)  # (L,) of them, every piece delivered
        self.clock = 0  # episodes started
        self.fresh = 0  # new levels handed out (the unlimited pool's next index)
        self.playing = np.zeros(worlds, dtype=np.int64)  # (W,) each world's level now
        self.trained = np.zeros(worlds, dtype=bool)  # (W,) its episode is a replay
        self.total = np.zeros(worlds)  # (W,) the running episode's positive value loss
        self.steps = np.zeros(worlds, dtype=np.int64)  # (W,) and its steps

    # -- drawing ---------------------------------------------------------------------------

    def next(self, count: int, worlds: np.ndarray | None = None) -> np.ndarray:
        """(count,) int64 pool indices for the new episodes of ``worlds`` (count,), in world
        order; each world's kind (replay or new) is kept for :data:`TRAINED_KEY`."""
        worlds = np.arange(count) if worlds is None else np.asarray(worlds)
        picks = np.empty(count, dtype=np.int64)
        for i, world in enumerate(worlds.tolist()):
            self.clock += 1
            new = self._new_level()
            replay = self.scored.any() and (new is None or self.rng.random() < self.replay)
            pick = self._replayed() if replay else new
            if pick is None:  # nothing scored yet and no new level left: any played one
                pick = int(self.rng.integers(len(self.layouts)))
            if not replay and new is not None:
                self.fresh += 1
            self.played[pick] = True
            self.last[pick] = self.clock
            self.playing[world], self.trained[world] = pick, replay or not self.robust
            picks[i] = pick
        self.cursor += count
        return picks

    def _new_level(self) -> int | None:
        """The level a new episode would play: the pool's next (unlimited), or an unplayed
        one drawn uniformly; None when there is none left."""
        if self.unlimited:
            return self.fresh if self.fresh < len(self.layouts) else None
        unplayed = np.flatnonzero(~self.played)
        if not unplayed.size:
            return None
        return int(unplayed[self.rng.integers(unplayed.size)])

    def replay_probabilities(self) -> np.ndarray:
        """(L,) float64: the probability of each level for a replay (0 for unscored ones)."""
        candidates = np.flatnonzero(self.scored)
        order = np.argsort(-self.scores[candidates], kind="stable")  # rank 1: highest score
        rank = np.empty(candidates.size)
        rank[order] = np.arange(1, candidates.size + 1)
        by_score = (1.0 / rank) ** (1.0 / self.temperature)
        by_score /= by_score.sum()
        stale = (self.clock - self.last[candidates]).astype(np.float64)
        by_age = stale / stale.sum() if stale.sum() > 0 else np.full(stale.size, 1 / stale.size)
        out = np.zeros(len(self.layouts))
        out[candidates] = (1 - self.staleness) * by_score + self.staleness * by_age
        return out

    def _replayed(self) -> int:
        probabilities = self.replay_probabilities()
        cumulative = np.cumsum(probabilities)
        index = int(np.searchsorted(cumulative, self.rng.random() * cumulative[-1], "right"))
        return min(index, len(cumulative) - 1)

    # -- scoring ---------------------------------------------------------------------------

    def episodes_ended(self, worlds: np.ndarray, delivered: np.ndarray) -> None:
        """The episodes of ``worlds`` (K,) ended, ``delivered`` (K,) bool: every piece; the
        learnability score of each one's level."""
        for world, won in zip(np.asarray(worlds).tolist(), np.asarray(delivered).tolist()):
            level = int(self.playing[world])
            self.plays[level] += 1
            self.wins[level] += int(won)
            if self.score_kind == "learnability":
                p = (self.wins[level] + 1) / (self.plays[level] + 2)
                self.scores[level] = p * (1 - p)
                self.scored[level] = True

    def add_value_losses(self, values: np.ndarray, levels: np.ndarray, done: np.ndarray) -> None:
        """Per-step positive value losses ``values`` ``[T, W]`` (float) of a batch, time-major,
        the level of each step's episode ``levels`` ``[T, W]`` (int, :data:`LEVEL_KEY`) and
        ``done`` ``[T, W]`` (bool, the step ended its world's episode): each finished
        episode's mean becomes its level's score (``plr_score = "value_loss"``). The steps
        of an episode still running are kept for the next batch."""
        if self.score_kind != "value_loss":
            return
        for t in range(values.shape[0]):
            self.total += values[t]
            self.steps += 1
            for world in np.flatnonzero(done[t]).tolist():
                level = int(levels[t, world])
                self.scores[level] = self.total[world] / max(int(self.steps[world]), 1)
                self.scored[level] = True
                self.total[world], self.steps[world] = 0.0, 0

    # -- checkpoints -----------------------------------------------------------------------

    def state_dict(self) -> dict:
        """The draws' state, the arrays as tensors (checkpoints load with weights_only)."""
        state = super().state_dict()
        for name in _ARRAYS:
            state[name] = torch.from_numpy(getattr(self, name).copy())
        state.update(clock=self.clock, fresh=self.fresh)
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        for name in _ARRAYS:
            setattr(self, name, state[name].numpy().copy())
        self.clock, self.fresh = int(state["clock"]), int(state["fresh"])

    def describe(self) -> str:
        base = super().describe()
        form = "Robust PLR" if self.robust else "PLR (new levels trained on too)"
        return (
            f"{base}; {form} (replay {self.replay:g}, staleness {self.staleness:g}, "
            f"temperature {self.temperature:g}, scores by {self.score_kind}): "
            f"{self.fresh} new levels and {self.clock - self.fresh} replays started"
        )


_ARRAYS = (
    "scored", "played", "scores", "last", "plays", "wins", "playing", "trained", "total",
    "steps",
)  # fmt: skip


__all__ = ["CURRICULA", "LEVEL_KEY", "PLR_SCORES", "PrioritisedLevels", "TRAINED_KEY"]
