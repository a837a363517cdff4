"""The rules stepper: B worlds over :mod:`warehouse.rules`, each world with its own layout.

This is the stateful loop around the pure rules that the rules paths share: the PettingZoo
env's rules backend (B = 1; a new layout every episode, moving pieces, the collect action)
and the Gymnasium vector env (B = N, :mod:`warehouse.vector`). It owns the state, the step
limit, the collect mode and the moving-pieces draws; it never decides when a world resets
or which layout it plays (its callers do), and it has no PettingZoo or Gymnasium in it.

The worlds play the layouts of one :class:`~warehouse.types.LayoutSet` (a fixed pool, or a
set of one that the caller replaces each episode); pieces are padded to ``n_pieces`` slots
(:data:`~warehouse.types.ABSENT` where a layout has fewer), so the observation's length is
the same for every world and every episode.
"""

from __future__ import annotations

import numpy as np

from . import rules
from .types import ABSENT, Layout, LayoutSet, ObservationConfig, Rewards, State, StepOutcome


class RulesStepper:
    """B worlds stepped by :func:`warehouse.rules.step` (see the module doc).

    Args:
        layouts: the layouts the worlds play (a :class:`LayoutSet`, or one :class:`Layout`).
        batch: B, the number of worlds.
        rewards: Eq. 3.1's terms.
        config: the observation settings.
        max_steps: the step limit (truncation), or None.
        collect: ``"step"`` or ``"action"``.
        piece_motion: the probability p that a piece in the world moves after a step.
        n_pieces: piece slots per world (at least the set's largest piece count).
    """

    def __init__(
        self,
        layouts: LayoutSet | Layout,
        batch: int,
        rewards: Rewards,
        config: ObservationConfig,
        max_steps: int | None,
        collect: str = "step",
        piece_motion: float = 0.0,
        n_pieces: int | None = None,
    ) -> None:
        self.layouts = layouts if isinstance(layouts, LayoutSet) else LayoutSet([layouts])
        self.batch, self.rewards, self.config = batch, rewards, config
        self.max_steps, self.collect, self.piece_motion = max_steps, collect, piece_motion
        self.n_pieces = max(self.layouts.n_pieces, n_pieces or 0)
        self.state = self._fresh(np.zeros(batch, dtype=np.int64))

    def _fresh(self, layout_id: np.ndarray) -> State:
        state = rules.initial_state(self.layouts, layout_id=layout_id)
        pad = self.n_pieces - state.owner.shape[1]
        if pad:
            state.owner = np.pad(state.owner, ((0, 0), (0, pad)), constant_values=ABSENT)
            state.pieces = np.pad(state.pieces, ((0, 0), (0, pad), (0, 0)))
        return state

    def set_layouts(self, layouts: LayoutSet | Layout) -> None:
        """Play ``layouts`` from the next :meth:`reset` on (its piece count must fit)."""
        self.layouts = layouts if isinstance(layouts, LayoutSet) else LayoutSet([layouts])
        if self.layouts.n_pieces > self.n_pieces:
            raise ValueError(
                f"a layout with {self.layouts.n_pieces} pieces does not fit the stepper's "
                f"{self.n_pieces} piece slots"
            )

    def reset(self, worlds: np.ndarray | None = None, layout_id: np.ndarray | None = None) -> None:
        """Start a new episode in the worlds ``worlds`` ((B,) bool; None: all), playing
        ``layout_id`` ((B,) ints into the layouts; None: layout 0)."""
        ids = np.zeros(self.batch, np.int64) if layout_id is None else np.asarray(layout_id)
        if worlds is None:
            self.state = self._fresh(ids.astype(np.int64))
            return
        state, w = self.state, np.flatnonzero(worlds)
        fresh = self._fresh(ids[w].astype(np.int64))
        state.positions[w] = fresh.positions
        state.owner[w] = fresh.owner
        state.active[w] = True
        state.steps[w] = 0
        state.pieces[w] = fresh.pieces
        state.layout_id[w] = fresh.layout_id

    def step(self, actions: np.ndarray, draws: np.ndarray | None = None) -> StepOutcome:
        """One step of every world: ``actions`` (B, n) ints, inactive robots' ignored;
        ``draws`` (B, P, 2) floats in [0, 1) for the moving pieces (:func:`rules.move_pieces`;
        needed when ``piece_motion > 0``; ``draws[b, :, 0] = 1`` keeps world b's pieces)."""
        self.state, outcome = rules.step(
            self.layouts, self.state, actions, self.rewards, self.max_steps, self.collect
        )
        if self.piece_motion > 0:
            self.state = rules.move_pieces(self.layouts, self.state, self.piece_motion, draws)
        return outcome

    def motion_draws(self, rng: np.random.Generator) -> np.ndarray | None:
        """One world's draws for :meth:`step` from ``rng``, (1, P, 2); None without motion."""
        if self.piece_motion <= 0:
            return None
        return rng.random((1, self.n_pieces, 2))

    def observe(self) -> np.ndarray:
        """(B, n, D) float32: every robot's observation."""
        return rules.observe(self.layouts, self.state, self.config)

    def layout_of(self, world: int) -> Layout:
        """The layout world ``world`` plays."""
        return self.layouts[int(self.state.layout_id[world])]

    def set_state(self, state: State) -> None:
        """Take over ``state`` (a snapshot's), padded to the stepper's piece slots."""
        state = state.copy()
        if state.layout_id is None:
            state.layout_id = np.zeros(len(state.steps), dtype=np.int64)
        if state.pieces is None:
            cells = [self.layouts[int(i)].pieces for i in state.layout_id]
            width = state.owner.shape[1]
            state.pieces = np.zeros((len(cells), width, 2), dtype=np.int64)
            for b, one in enumerate(cells):
                if one:
                    state.pieces[b, : len(one)] = one
        pad = self.n_pieces - state.owner.shape[1]
        if pad > 0:
            state.owner = np.pad(state.owner, ((0, 0), (0, pad)), constant_values=ABSENT)
            state.pieces = np.pad(state.pieces, ((0, 0), (0, pad), (0, 0)))
        self.state = state
