"""``warehouse_v2`` as PettingZoo users import an environment::

    from warehouse import warehouse_v2
    env = warehouse_v2.parallel_env(map="fleet_3")   # or warehouse_v2.env(...), raw_env(...)

The same functions as :mod:`warehouse` (docs/ECOSYSTEM.md, version history).
"""

from .env import env, parallel_env, raw_env

__all__ = ["env", "parallel_env", "raw_env"]
