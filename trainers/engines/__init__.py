"""The engines that train an agent: one simulation through PettingZoo (``single``), S
simulations batched (``batched``), the Q-table baseline (``tabular``), and the parts the DQN
engines share (``dqn``, ``rows``, ``episodes``, ``wrapper``, ``batched_env``)."""
