"""Many simulations as one batched computation (the reproduction's engine).

``BatchedWarehouseEnv`` steps S single-robot worlds as one TorchRL env over the compiled
transition tables; ``EnsembleMLP`` holds S independent Q-networks; ``PerSimulationSampler``
draws each simulation's minibatch from its own replay memory; ``EnsembleEpsilonGreedy`` keeps
each simulation's thesis schedule; ``train_simulations`` runs them with TorchRL's collector,
replay buffer and ``DQNLoss``. Every simulation uses only its own random generators, so a batch
of k simulations reproduces k separate runs with the same seeds.
"""

from .engine import SimulationResult, SimulationSpec, train_simulations

__all__ = ["SimulationResult", "SimulationSpec", "train_simulations"]
