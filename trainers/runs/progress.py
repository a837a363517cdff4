"""A progress bar over episodes (return, epsilon, pieces): on a terminal only, never in logs."""

from __future__ import annotations

import sys


class Progress:
    """tqdm over ``total`` episodes when stderr is a terminal and ``enabled``; else silent."""

    def __init__(self, total: int, enabled: bool = True, initial: int = 0) -> None:
        self._bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, unit="ep", dynamic_ncols=True)

    def update(self, row: dict) -> None:
        if self._bar is not None:
            self._bar.set_postfix(
                ret=f"{row['return']:.0f}",
                eps=f"{row['epsilon']:.3f}",
                pieces=row["pieces"],
                refresh=False,
            )
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
