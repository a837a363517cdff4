"""The engines that train an agent: one simulation through PettingZoo (``pettingzoo``), S
simulations batched (``batched``), one learner on many maps (``many_maps``), the Q-table
baseline (``tabular``), and the parts the network engines share (``network_parts``, ``rows``,
``episodes``, ``wrapper``, ``batched_env``)."""
