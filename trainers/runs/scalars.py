"""Scalars for TensorBoard (TorchRL's ``TensorboardLogger``): per episode and per learning step.

``episode/return``, ``episode/steps``, ``episode/pieces``, ``episode/epsilon``,
``episode/mean_loss``, ``episode/env_steps`` and ``episode/updates`` by episode;
``learning/loss``, ``learning/mean_q`` (the Q-value of the sampled actions) and
``learning/td_error`` (mean |y - Q|) by update count, averaged over each collector batch.
"""

from __future__ import annotations

import math


def log_scalars(logger, row: dict, updates: int | None = None) -> None:
    """Episode scalars to a TorchRL logger (TensorBoard), if any, by episode."""
    if logger is None:
        return
    for key in ("return", "steps", "pieces", "epsilon", "mean_loss", "env_steps"):
        value = row[key]
        if not (isinstance(value, float) and math.isnan(value)):
            logger.log_scalar(f"episode/{key}", float(value), step=row["episode"])
    if updates is not None:
        logger.log_scalar("episode/updates", float(updates), step=row["episode"])


def log_learning(logger, learner, member: int) -> None:
    """The last learning step's loss, mean Q-value and mean |TD error| of ``member``, by
    update count."""
    if logger is None or not learner.last_stats:
        return
    for key, values in learner.last_stats.items():
        logger.log_scalar(f"learning/{key}", float(values[member]), step=learner.updates)
