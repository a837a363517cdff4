"""Episode bookkeeping of S simulations of n robots, from the steps of collected batches.

Every network engine converts its collected batch into the same arrays (``StepArrays``) and feeds
them here, so a simulation's metrics rows are computed by one piece of code whatever engine ran
it. A simulation stops recording rows once it has ``limit`` episodes: the episodes that end
after it (in the collector batch of its last) wait as ``late`` rows, and the episode in
progress keeps counting, so a finished run can be extended exactly (``--resume --episodes``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np

from ..runs.scalars import log_scalars

#: The episode limit of a log with one slot per world (its engine counts the episodes).
NO_LIMIT = 1 << 62


@dataclass(frozen=True)
class EpisodeRow:
    """One finished episode: a row of ``metrics.csv`` (less the wall time)."""

    episode: int
    total_return: float
    steps: int
    pieces: int
    reached_goal: bool
    epsilon: float
    mean_loss: float
    env_steps: int
    robot_blocks: int = 0
    """Moves refused because of another robot, summed over the robots (0 for one robot)."""

    def as_metrics(self) -> dict:
        """The row as ``metrics.csv`` names its fields (``return`` for ``total_return``)."""
        return {
            "episode": self.episode,
            "return": self.total_return,
            "steps": self.steps,
            "pieces": self.pieces,
            "reached_goal": self.reached_goal,
            "epsilon": self.epsilon,
            "mean_loss": self.mean_loss,
            "env_steps": self.env_steps,
            "robot_blocks": self.robot_blocks,
        }


class StepArrays(NamedTuple):
    """T env steps of S simulations of n robots, as numpy arrays."""

    reward: np.ndarray  # (T, S) float: the team's reward (sum over robots)
    done: np.ndarray  # (T, S) bool: the episode ended at this step
    finishing: np.ndarray  # (T, S, n) bool: the robot finished at this step
    terminated: np.ndarray  # (T, S, n) bool: it finished by reaching the goal
    carrying: np.ndarray  # (T, S, n) int: pieces it carries after the step
    epsilon: np.ndarray  # (T, S) float: the epsilon the step was taken with
    robot_blocks: np.ndarray | None = None  # (T, S) int: robots refused by another robot


def one_robot_steps(
    reward: np.ndarray,
    done: np.ndarray,
    reached: np.ndarray,
    carrying: np.ndarray,
    epsilon: np.ndarray,
) -> StepArrays:
    """T steps of E one-robot worlds as :class:`StepArrays` ``[T, E]``, from ``[T, E]``
    arrays: the reward, whether the episode ended at the step, whether it ended at the goal,
    the pieces carried after the step, the epsilon the step was taken with."""
    done = np.asarray(done, dtype=bool)
    return StepArrays(
        reward=np.asarray(reward, dtype=np.float64),
        done=done,
        finishing=done[..., None],
        terminated=(done & np.asarray(reached, dtype=bool))[..., None],
        carrying=np.asarray(carrying, dtype=np.int64)[..., None],
        epsilon=np.asarray(epsilon, dtype=np.float64),
    )


def one_episode(
    reward: list[float], carrying: list[int], reached: bool, epsilon: list[float] | float = 0.0
) -> StepArrays:
    """One robot's whole episode of T steps as :class:`StepArrays` ``[T, 1]``: the reward and
    the pieces it carries after each step, whether it ended at the goal (else at the step
    limit), the epsilon of each step (or one for all). For the learners that play an episode
    through the compiled table (the supervised learner's trials)."""
    steps = len(reward)
    last = np.zeros((steps, 1), dtype=bool)
    last[-1] = True  # the robot finishes at the last step, at the goal or the step limit
    return one_robot_steps(
        np.array(reward, dtype=np.float64)[:, None],
        last,
        last & reached,
        np.array(carrying, dtype=np.int64)[:, None],
        np.broadcast_to(np.asarray(epsilon, dtype=np.float64), (steps,))[:, None].copy(),
    )


class EpisodeLog:
    """Running episodes of S simulations; ``rows[i]`` are simulation ``i``'s finished ones."""

    def __init__(self, members: int, robots: int, limit: int) -> None:
        #: Episodes to record per simulation; may be raised to extend finished runs.
        self.limit = limit
        self.count = np.zeros(members, dtype=np.int64)
        self.env_steps = np.zeros(members, dtype=np.int64)
        self._return = np.zeros(members)
        self._steps = np.zeros(members, dtype=np.int64)
        self._loss_sum = np.zeros(members)
        self._loss_count = np.zeros(members, dtype=np.int64)
        self._blocks = np.zeros(members, dtype=np.int64)
        self._pieces = np.zeros((members, robots), dtype=np.int64)
        self._reached = np.zeros((members, robots), dtype=bool)
        #: the robots that finished in the running episode: a robot absent from its level
        #: (docs/RULES.md section 10.7) never does, and is not asked to reach the goal
        self._seen = np.zeros((members, robots), dtype=bool)
        self.rows: list[list[EpisodeRow]] = [[] for _ in range(members)]
        #: per simulation, the episodes that ended after its ``limit``-th (in the collector
        #: batch of its last, numbered on): logged first when the limit is raised (a run
        #: extended with ``--resume --episodes``), as the uninterrupted run logs them
        self.late: list[list[EpisodeRow]] = [[] for _ in range(members)]

    @property
    def learning(self) -> np.ndarray:
        """(S,) bool: simulations that have not reached their episode count."""
        return self.count < self.limit

    def ended(self, i: int) -> int:
        """Simulation ``i``'s episodes ended so far, those after its limit included."""
        return int(self.count[i]) + len(self.late[i])

    def take_late(self, i: int) -> list[EpisodeRow]:
        """Count simulation ``i``'s late episodes up to the (raised) limit as its own and
        return them in order; those still past the limit stay late."""
        taken = []
        while self.late[i] and self.count[i] < self.limit:
            self.count[i] += 1
            row = self.late[i].pop(0)
            self.rows[i].append(row)
            taken.append(row)
        return taken

    def add_losses(self, losses: np.ndarray) -> None:
        """``losses`` (U, S): the loss of each update, counted in each running episode."""
        if len(losses):
            self._loss_sum += losses.sum(axis=0, dtype=np.float64)
            self._loss_count += len(losses)

    def add_loss_sum(self, total: float, count: int) -> None:
        """``count`` losses summing to ``total``, counted in every running episode (a learner
        that sums its own, in its own order: the Q-table's squared TD errors)."""
        self._loss_sum += total
        self._loss_count += count

    def consume(self, steps: StepArrays) -> list[tuple[int, EpisodeRow]]:
        """Feed T steps; returns ``(simulation, row)`` for each episode that ended in them
        while its simulation was learning (those after its ``limit``-th go to ``late``)."""
        ended = []
        for t in range(steps.reward.shape[0]):
            live = self.learning
            self.env_steps += 1
            self._return += steps.reward[t]
            self._steps += 1
            if steps.robot_blocks is not None:
                self._blocks += steps.robot_blocks[t]
            finishing = steps.finishing[t]
            self._pieces = np.where(finishing, steps.carrying[t], self._pieces)
            self._reached = np.where(finishing, steps.terminated[t], self._reached)
            self._seen |= finishing
            for i in np.flatnonzero(steps.done[t]):
                losses = self._loss_count[i]
                row = EpisodeRow(
                    episode=self.ended(int(i)) + 1,
                    total_return=float(self._return[i]),
                    steps=int(self._steps[i]),
                    pieces=int(self._pieces[i].sum()),
                    reached_goal=bool((self._reached[i] | ~self._seen[i]).all()),
                    epsilon=float(steps.epsilon[t, i]),
                    mean_loss=float(self._loss_sum[i] / losses) if losses else float("nan"),
                    env_steps=int(self.env_steps[i]),
                    robot_blocks=int(self._blocks[i]),
                )
                if not live[i]:  # past the limit: kept for a run extended
                    self.late[i].append(row)
                    continue
                self.count[i] += 1
                self.rows[i].append(row)
                ended.append((int(i), row))
            done = steps.done[t]
            for array in (
                self._return,
                self._steps,
                self._loss_sum,
                self._loss_count,
                self._blocks,
            ):
                array[done] = 0
            self._pieces[done] = 0
            self._reached[done] = False
            self._seen[done] = False
        return ended

    def state_dict(self) -> dict:
        """Plain data for a checkpoint."""
        return {
            "count": self.count.tolist(),
            "env_steps": self.env_steps.tolist(),
            "return": self._return.tolist(),
            "steps": self._steps.tolist(),
            "loss_sum": self._loss_sum.tolist(),
            "loss_count": self._loss_count.tolist(),
            "blocks": self._blocks.tolist(),
            "pieces": self._pieces.tolist(),
            "reached": self._reached.tolist(),
            "seen": self._seen.tolist(),
            "rows": [[list(asdict(r).values()) for r in rows] for rows in self.rows],
            "late": [[list(asdict(r).values()) for r in rows] for rows in self.late],
        }

    def load_state_dict(self, state: dict) -> None:
        self.count = np.array(state["count"], dtype=np.int64)
        self.env_steps = np.array(state["env_steps"], dtype=np.int64)
        self._return = np.array(state["return"], dtype=np.float64)
        self._steps = np.array(state["steps"], dtype=np.int64)
        self._loss_sum = np.array(state["loss_sum"], dtype=np.float64)
        self._loss_count = np.array(state["loss_count"], dtype=np.int64)
        self._blocks = np.array(state.get("blocks", np.zeros_like(self.count)), dtype=np.int64)
        self._pieces = np.array(state["pieces"], dtype=np.int64)
        self._reached = np.array(state["reached"], dtype=bool)
        # a checkpoint from before robot ranges: every robot counted, as it was then
        self._seen = np.array(state.get("seen", np.ones_like(self._reached)), dtype=bool)
        self.rows = [[EpisodeRow(*r) for r in rows] for rows in state["rows"]]
        late = state.get("late", [[] for _ in self.rows])  # none kept before 2026-12-24
        self.late = [[EpisodeRow(*r) for r in rows] for rows in late]


class MemberWorldsLog:
    """The episodes of S simulations (members) of W worlds each, read from a per-world
    :class:`EpisodeLog` of S * W slots (member-major, no episode limit): each member's are
    numbered 1, 2, ... in the order they end (world by world within a step), each row's
    ``env_steps`` the steps of the member's W worlds up to its end, as one run over W worlds
    numbers them (:class:`WorldsLog`); a member's rows stop at ``limit``. It answers as an
    :class:`EpisodeLog` of S members does (``count``, ``limit``, ``learning``, ``rows``,
    ``consume``), so the batched engine counts a batch of members of W worlds as it counts
    members of one."""

    def __init__(self, log: EpisodeLog, worlds: int, limit: int) -> None:
        self.log, self.worlds, self.limit = log, worlds, limit
        members = len(log.count) // worlds
        self.count = np.zeros(members, dtype=np.int64)
        self.rows: list[list[EpisodeRow]] = [[] for _ in range(members)]
        #: per member, its episodes after the ``limit``-th (:attr:`EpisodeLog.late`)
        self.late: list[list[EpisodeRow]] = [[] for _ in range(members)]

    @property
    def learning(self) -> np.ndarray:
        """(S,) bool: members that have not reached their episode count."""
        return self.count < self.limit

    ended = EpisodeLog.ended
    take_late = EpisodeLog.take_late

    def consume(self, steps: StepArrays) -> list[tuple[int, EpisodeRow]]:
        """Feed T steps ``[T, S * W]``; returns ``(member, row)`` for each episode of a member
        still learning that ended in them, in order."""
        ended = []
        for slot, row in self.log.consume(steps):
            k = slot // self.worlds
            row = replace(row, episode=self.ended(k) + 1, env_steps=row.env_steps * self.worlds)
            if self.count[k] >= self.limit:  # past the limit: kept for a run extended
                self.late[k].append(row)
                continue
            self.count[k] += 1
            self.rows[k].append(row)
            ended.append((k, row))
        self.log.rows = [[] for _ in self.log.rows]  # numbered here; the slots keep none
        return ended

    def state_dict(self) -> dict:
        rows = [[list(asdict(r).values()) for r in member] for member in self.rows]
        late = [[list(asdict(r).values()) for r in member] for member in self.late]
        return {"count": self.count.tolist(), "rows": rows, "late": late}

    def load_state_dict(self, state: dict) -> None:
        self.count = np.array(state["count"], dtype=np.int64)
        self.rows = [[EpisodeRow(*r) for r in rows] for rows in state["rows"]]
        late = state.get("late", [[] for _ in self.rows])  # none kept before 2026-12-24
        self.late = [[EpisodeRow(*r) for r in rows] for rows in late]

    def kept(self, log: EpisodeLog, keep: list[int]) -> MemberWorldsLog:
        """This log for the members ``keep`` only, over ``log`` (the kept worlds' slots)."""
        kept = MemberWorldsLog(log, self.worlds, self.limit)
        kept.count = self.count[keep].copy()
        kept.rows = [list(self.rows[k]) for k in keep]
        kept.late = [list(self.late[k]) for k in keep]
        return kept


def log_ended(ended, run, logger, progress, updates: int, wall) -> None:
    """Log the episodes a batch ended (``ended``: ``(simulation, EpisodeRow)`` pairs of one
    simulation): each row, with ``wall()`` (the run's wall time so far), goes to the run's
    ``metrics.csv``, to TensorBoard (``logger``, may be None; at ``updates``) and to the
    progress display (:meth:`WorldsLog.write`'s last step, for every engine in the one loop)."""
    if not ended:
        return
    now = wall()  # one wall time for the batch's rows: they ended in the same batch
    rows = []
    for _, row in ended:
        metrics = row.as_metrics()
        metrics["wall_s"] = now
        rows.append(metrics)
        log_scalars(logger, metrics, updates)
        progress.update(metrics)
    run.log_episodes(rows)


class WorldsLog:
    """The episodes of one simulation that steps W worlds (``worlds``), numbered 1, 2, ... in
    the order they end (world by world within a step), each row's ``env_steps`` the steps of
    all W worlds up to its end; rows after the run's ``episodes``-th wait (``unlogged``,
    kept in the checkpoint) for a run extended with ``--resume --episodes``. ``log``: the
    per-world :class:`EpisodeLog` to read (one with no episode limit; a new one when None).
    One world: the rows of :class:`EpisodeLog` for one simulation, unchanged."""

    def __init__(
        self, worlds: int, robots: int, episodes: int, log: EpisodeLog | None = None
    ) -> None:
        self.worlds, self.episodes = worlds, episodes
        self.log = log if log is not None else EpisodeLog(worlds, robots, NO_LIMIT)
        self.done = 0
        self.unlogged: list[EpisodeRow] = []
        self._last: EpisodeRow | None = None

    @property
    def env_steps(self) -> int:
        """Env steps of all the worlds so far."""
        return int(self.log.env_steps.sum())

    @property
    def logged_env_steps(self) -> int:
        """The env steps up to the end of the last episode logged (0 before the first): the
        env steps of the run's episodes."""
        if self._last is None:  # nothing logged in this process: a resumed log's own rows
            rows = [row for slot in self.log.rows for row in slot]
            return max((row.env_steps for row in rows), default=0) * self.worlds
        return self._last.env_steps

    def add_losses(self, losses: list[float]) -> None:
        """The losses of a batch's updates, counted in every world's running episode."""
        column = np.asarray(losses, dtype=np.float64).reshape(-1, 1)
        self.log.add_losses(np.repeat(column, self.worlds, axis=1))

    def consume(self, steps: StepArrays) -> list[EpisodeRow]:
        """The rows of the episodes that ended in ``steps`` (``[T, W]``), in order, their
        ``env_steps`` those of all W worlds (the worlds step together)."""
        ended = [
            replace(row, env_steps=row.env_steps * self.worlds)
            for _, row in self.log.consume(steps)
        ]
        self.log.rows = [[] for _ in self.log.rows]  # returned; the checkpoint stays small
        return ended

    def take_waiting(self) -> list[EpisodeRow]:
        """The rows kept after the run's last episode (a run extended: log them first)."""
        waiting, self.unlogged = self.unlogged, []
        return waiting

    def write(self, rows: list[EpisodeRow], run, logger, progress, updates: int, wall) -> None:
        """Number ``rows`` and log them as :func:`log_ended` does, up to the run's last
        episode; keep the rest."""
        numbered = []
        for row in rows:
            if self.done == self.episodes:
                self.unlogged.append(row)
                continue
            self.done += 1
            self._last = replace(row, episode=self.done)
            numbered.append((0, self._last))
        log_ended(numbered, run, logger, progress, updates, wall)
