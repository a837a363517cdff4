"""Wording shared by every message the package prints: one home for plurals."""

from __future__ import annotations


def count(n: int, word: str) -> str:
    """``n`` and ``word``, plural unless ``n`` is 1: ``count(1, "piece") == "1 piece"``,
    ``count(3, "piece") == "3 pieces"``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


__all__ = ["count"]
