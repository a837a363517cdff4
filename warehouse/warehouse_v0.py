"""``warehouse_v0``, kept for code written against it: v1 only added options whose defaults
keep v0's env transition for transition, so these are the functions of
:mod:`warehouse.warehouse_v1` (v1's ``state()`` included)::

    from warehouse import warehouse_v0
    env = warehouse_v0.parallel_env(map="simple_3")
"""

from .warehouse_v1 import env, parallel_env, raw_env

__all__ = ["env", "parallel_env", "raw_env"]
