"""A progress bar over episodes (return, epsilon, pieces): on a terminal only, never in logs."""

from __future__ import annotations

import sys
from collections import deque

#: The plain line's ETA reads the pace of the episodes of the last this many seconds: a run's
#: early episodes (a random warm-up, short learned ones) are no guide to its later ones.
PACE_WINDOW_S = 30.0


class RecentPace:
    """Episodes a second over the last :data:`PACE_WINDOW_S` seconds, from samples of
    (time, episodes done), counted from the first sample with more episodes done than at
    ``start``: the start-up before it (imports, building the worlds, a batch's first
    collector batch) is no guide to the pace, and the pace is 0 (unknown) until then."""

    def __init__(self, start: float, done: int) -> None:
        self._samples = deque([(start, done)])
        self._started = False

    def rate(self, now: float, done: int) -> float:
        """The pace up to ``now``, when ``done`` episodes are done (a new sample)."""
        samples = self._samples
        if not self._started:
            if done == samples[0][1]:
                return 0.0
            self._started = True  # the first work done: the pace counts from here
            samples[0] = (now, done)
            return 0.0
        samples.append((now, done))
        while len(samples) > 2 and now - samples[1][0] >= PACE_WINDOW_S:
            samples.popleft()  # keep one sample at least the window old
        then, done_then = samples[0]
        return (done - done_then) / (now - then) if now > then else 0.0


class Progress:
    """Progress of one run's ``total`` episodes when ``enabled``: tqdm when the stream
    (stderr) is a terminal, else one plain line every ``interval`` seconds (logs, CI, a
    notebook's captured output), so a long run is never silent. The line's ETA comes from the
    recent pace (:data:`PACE_WINDOW_S`; tqdm smooths its own). ``epsilon``: show the
    exploration rate (False for learners without one, the actor-critics)."""

    def __init__(
        self,
        total: int,
        enabled: bool = True,
        initial: int = 0,
        interval: float = 5.0,
        stream=None,
        epsilon: bool = True,
    ) -> None:
        import time

        self._bar = None
        self._stream = stream if stream is not None else sys.stderr
        self.total, self.done, self._initial = total, initial, initial
        self.interval, self.enabled, self.epsilon = interval, enabled, epsilon
        self._start = self._last = time.perf_counter()
        self._pace = RecentPace(self._start, initial)
        if enabled and self._stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, initial=initial, unit="ep", dynamic_ncols=True, file=self._stream
            )

    def update(self, row: dict) -> None:
        import time

        self.done += 1
        if self._bar is not None:
            shown = {"ret": f"{row['return']:.0f}"}
            if self.epsilon:
                shown["eps"] = f"{row['epsilon']:.3f}"
            self._bar.set_postfix(**shown, pieces=row["pieces"], refresh=False)
            self._bar.update(1)
            return
        now = time.perf_counter()
        if self.enabled and now - self._last >= self.interval:
            self._last = now
            rate = self._pace.rate(now, self.done)
            eta = f"ETA {(self.total - self.done) / rate:.0f} s" if rate > 0 else "ETA unknown"
            epsilon = f"epsilon {row['epsilon']:.3f}, " if self.epsilon else ""
            print(
                f"episode {self.done}/{self.total}: return {row['return']:.0f}, {epsilon}"
                f"pieces {row['pieces']}, {now - self._start:.0f} s elapsed, {eta}",
                file=self._stream,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class BatchProgress:
    """Progress of many simulations or trials: a live bar on a terminal, else one plain line
    every ``interval`` seconds (and one at the end), on stderr.

    ``update(episodes=, finished=, optimal=)`` adds work done; the line shows simulations (or
    trials) done of the total, episodes done of the total, elapsed time, an ETA from the
    recent episode rate (:data:`PACE_WINDOW_S`: a fleet's first episodes run to the step
    limit, a warm-up's are quick), and the running count of optimally performed greedy
    results.
    """

    def __init__(
        self,
        total: int,
        episodes_per_item: int,
        what: str = "simulations",
        done: int = 0,
        interval: float = 5.0,
        stream=None,
        optimal: int = 0,
        episodes: tuple[int, int] | None = None,
    ) -> None:
        import time

        self.total, self.what, self.interval = total, what, interval
        self.total_episodes = total * episodes_per_item
        self.done, self.episodes, self.optimal = done, done * episodes_per_item, optimal
        if episodes is not None:  # items of different lengths: (episodes done, in all)
            self.episodes, self.total_episodes = episodes
        self._stream = stream if stream is not None else sys.stderr
        self._start = self._last = time.perf_counter()
        self._pace = RecentPace(self._start, self.episodes)
        self._bar = None
        if self._stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total_episodes, initial=self.episodes, unit="ep", file=self._stream,
                dynamic_ncols=True,
            )  # fmt: skip

    def update(self, episodes: int = 0, finished: int = 0, optimal: int = 0) -> None:
        import time

        self.episodes += episodes
        self.done += finished
        self.optimal += optimal
        if self._bar is not None:
            self._bar.set_postfix_str(self._counts(), refresh=False)
            self._bar.update(episodes)
            return
        now = time.perf_counter()
        if now - self._last >= self.interval:
            self._last = now
            print(self.line(), file=self._stream, flush=True)

    def _counts(self) -> str:
        return f"{self.done}/{self.total} {self.what}, {self.optimal} optimal"

    def line(self) -> str:
        import time

        now = time.perf_counter()
        elapsed = now - self._start
        rate = self._pace.rate(now, self.episodes)
        left = self.total_episodes - self.episodes
        eta = f"ETA {left / rate:.0f} s" if rate > 0 else "ETA unknown"
        return (
            f"{self._counts()}, {self.episodes:,}/{self.total_episodes:,} episodes, "
            f"{elapsed:.0f} s elapsed, {eta}"
        )

    def close(self, final_line: bool = True) -> None:
        """End the display: close the bar, or print the last plain line (unless not
        ``final_line``: the work never started)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif final_line:
            print(self.line(), file=self._stream, flush=True)
