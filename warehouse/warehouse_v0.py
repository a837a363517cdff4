"""``warehouse_v0``, kept for code written against it: v1 only added options whose defaults
keep v0's env transition for transition, so these are the same functions as
:mod:`warehouse.warehouse_v1`::

    from warehouse import warehouse_v0
    env = warehouse_v0.parallel_env(map="simple_3")
"""

from .env import env, parallel_env, raw_env

__all__ = ["env", "parallel_env", "raw_env"]
