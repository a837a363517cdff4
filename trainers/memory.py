"""Replay memory per simulation: one TorchRL storage ``[capacity, S]``, one minibatch each.

The storage is TorchRL's ``LazyTensorStorage``, written round-robin (oldest replaced first);
a row holds one team row (:func:`trainers.engines.rows.team_rows`: the env step's n robot
transitions, n = 1 for one robot) of each of the S simulations. ``PerSimulationSampler`` is a
TorchRL ``Sampler`` that draws, for every simulation, uniform row indices from its own
generator, so simulation ``i`` sees only its own transitions and its draws do not depend on
the other members. ``ReplayBuffer.sample(n)`` returns ``[S, n]``.

One run is S = 1; a memory of ``buffer_size`` robot transitions holds
ceil(buffer_size / n) rows (:func:`trainers.q_learner.memory_rows`).
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler


class PerSimulationSampler(Sampler):
    """Uniform sampling with replacement within each simulation's column of the storage."""

    def __init__(self, seeds: list[int]) -> None:
        super().__init__()
        self.generators = [torch.Generator().manual_seed(s) for s in seeds]

    def sample(self, storage, batch_size: int) -> tuple[Any, dict]:
        size = len(storage)
        if size == 0:
            raise RuntimeError("cannot sample from an empty replay memory")
        rows = torch.stack(
            [torch.randint(size, (batch_size,), generator=g) for g in self.generators]
        )
        sims = torch.arange(len(self.generators)).unsqueeze(1).expand_as(rows)
        return (rows, sims), {}

    def _empty(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"generators": [g.get_state() for g in self.generators]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        for g, s in zip(self.generators, state_dict["generators"]):
            g.set_state(s)

    def dumps(self, path) -> None:  # pragma: no cover - TorchRL's file API, not used
        torch.save(self.state_dict(), path)

    def loads(self, path) -> None:  # pragma: no cover - TorchRL's file API, not used
        self.load_state_dict(torch.load(path, weights_only=True))


class MemberStorage(LazyTensorStorage):
    """TorchRL's ``LazyTensorStorage`` ``[capacity, S]`` whose draws ``(rows, members)`` (both
    ``[S, B]``, from :class:`PerSimulationSampler`) are gathered by one ``index_select`` per
    entry over the ``capacity * S`` flattened rows: the same elements as
    ``storage[rows, members]``, about three times faster than advanced indexing over two
    dimensions (the sampling of a fleet's wide observations was a tenth of an update)."""

    def get(self, index: Any) -> Any:
        ours = (
            isinstance(index, tuple)
            and len(index) == 2
            and all(isinstance(i, torch.Tensor) and i.dim() >= 1 for i in index)
            and index[0].shape == index[1].shape
            and self.initialized
            and self._storage.batch_dims == 2
        )
        if not ours:
            return super().get(index)
        rows, members = index
        storage = self._storage
        flat = (rows * storage.shape[1] + members).reshape(-1)

        def gather(entry: torch.Tensor) -> torch.Tensor:
            return entry.flatten(0, 1).index_select(0, flat).unflatten(0, rows.shape)

        return storage.apply(gather, batch_size=rows.shape)


def make_memory(capacity: int, seeds: list[int]) -> ReplayBuffer:
    """A replay buffer of ``capacity`` rows of S simulations (one seed each), sampled per
    simulation."""
    return ReplayBuffer(storage=MemberStorage(capacity), sampler=PerSimulationSampler(seeds))
