"""``warehouse_v1``, kept for code written against it::

    from warehouse import warehouse_v1
    env = warehouse_v1.parallel_env(map="fleet_3")   # or warehouse_v1.env(...), raw_env(...)

v2 changed only ``state()``: here it keeps v1's, every robot's observation concatenated
(``state="observations"``, which a caller may still override); everything else is
:mod:`warehouse.warehouse_v2`'s (docs/ECOSYSTEM.md, version history).
"""

from __future__ import annotations

from typing import Any

from .env import env as _env
from .env import parallel_env as _parallel_env
from .env import raw_env as _raw_env

#: v1's ``state()``.
STATE = "observations"


def parallel_env(*args: Any, state: str = STATE, **kwargs: Any):
    """:func:`warehouse.parallel_env` with v1's ``state()``."""
    return _parallel_env(*args, state=state, **kwargs)


def raw_env(*args: Any, state: str = STATE, **kwargs: Any):
    """:func:`warehouse.raw_env` with v1's ``state()``."""
    return _raw_env(*args, state=state, **kwargs)


def env(*args: Any, state: str = STATE, **kwargs: Any):
    """:func:`warehouse.env` with v1's ``state()``."""
    return _env(*args, state=state, **kwargs)


__all__ = ["env", "parallel_env", "raw_env"]
