"""The learning curve of a run: return per episode, its moving average, epsilon."""

from __future__ import annotations

import io
from pathlib import Path

from .files import atomic_write


def plot_learning_curve(rows: list[dict[str, str]], path: Path, title: str) -> None:
    import numpy as np
    from matplotlib.figure import Figure

    episodes = np.array([int(r["episode"]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    epsilon = np.array([float(r["epsilon"]) for r in rows])
    window = max(1, min(20, len(returns)))
    average = np.convolve(returns, np.ones(window) / window, mode="valid")
    # A bare Figure (no pyplot: no global state, nothing to close) with fixed margins, which
    # fit the labels at this size: tight_layout drew the figure once more only to find them.
    figure = Figure(figsize=(8, 4.5), dpi=100)
    figure.subplots_adjust(left=0.09, right=0.91, bottom=0.11, top=0.93)
    axes = figure.add_subplot()
    axes.plot(episodes, returns, color="#9ab", linewidth=0.8, label="return")
    axes.plot(
        episodes[window - 1 :],
        average,
        color="#136",
        linewidth=1.8,
        label=f"moving average ({window})",
    )
    axes.set_xlabel("episode")
    axes.set_ylabel("return")
    axes.set_title(title)
    twin = axes.twinx()
    twin.plot(episodes, epsilon, color="#c63", linewidth=1.2, label="epsilon")
    twin.set_ylabel("epsilon")
    twin.set_ylim(0, 1.05)
    lines = axes.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    axes.legend(lines[0] + more[0], lines[1] + more[1], loc="lower right", fontsize=8)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    atomic_write(path, buffer.getvalue())
