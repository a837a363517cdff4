"""Finished members leave a batch: the state of a batch's parts and env, kept for some members.

A batch of S simulations (:mod:`trainers.engines.batched`) holds every member's state stacked:
network, target and mixer parameters and Adam's moments ``[S, ...]``, exploration generators
and undrawn numbers, the replay memory ``[capacity, S, ...]``, the episode log and the worlds.
When members finish, the batch is rebuilt for the members still learning (a fresh
:func:`~trainers.engines.batched.build` of their specs) and given their state, cut out of the
old batch's by :func:`kept_state` and :func:`kept_snapshot`: the same path a resume takes from a
checkpoint, so the members that stay compute what they computed in the larger batch (up to the
float rounding of a smaller batch; docs/PERFORMANCE.md, "Finished members leave the batch",
counts such changes).

Every cut is to the new batch's own sizes, read from its fresh state. The observation width
stays (the batch is rebuilt with the old ``width``, so the networks keep their shapes); a
padded size that the new batch makes smaller, such as the worlds' most pieces, is cut: the
padding is zeros (no pieces), so every value the remaining members use is kept.
"""

from __future__ import annotations

from collections import OrderedDict

import torch


def fit(value: torch.Tensor, keep: torch.Tensor, like: torch.Size, member_dim: int = 0):
    """``value`` with only the members ``keep`` along ``member_dim``, every other dimension
    cut to ``like`` (the new batch's size of it; a padded size can only shrink)."""
    out = value.index_select(member_dim, keep)
    for dim, size in enumerate(like):
        if dim != member_dim and out.shape[dim] != size:
            if out.shape[dim] < size:
                raise ValueError(f"cannot grow dimension {dim} of {tuple(value.shape)} to {size}")
            out = out.narrow(dim, 0, size)
    return out.clone()


def _fit_tree(old, like, keep: torch.Tensor):
    """Every tensor of the nested dict ``old`` fitted to its namesake in ``like``."""
    if isinstance(old, dict):
        return {key: _fit_tree(value, like[key], keep) for key, value in old.items()}
    if isinstance(old, torch.Tensor) and old.dim() > 0:
        return fit(old, keep, like.shape)
    return old


def _pick(values: list, keep: list[int]) -> list:
    return [values[i] for i in keep]


def kept_state(
    old: dict, new: dict, keep: list[int], parameters: list[torch.Tensor], worlds: int = 1
) -> dict:
    """The parts' state (:meth:`NetworkParts.state_dict`) of the members ``keep`` of ``old``,
    shaped like ``new`` (the state of the parts built for those members); ``parameters``: the
    new learner's optimised parameters, in the optimiser's order; ``worlds``: W, each
    member's worlds (the episode log's slots, member-major)."""
    index = torch.tensor(keep, dtype=torch.int64)
    learner = dict(old["learner"])
    learner["network"] = _fit_tree(learner["network"], new["learner"]["network"], index)
    learner["loss"] = _fit_tree(learner["loss"], new["learner"]["loss"], index)
    learner["optimizer"] = kept_optimizer(learner["optimizer"], index, parameters)
    exploration = dict(old["exploration"])
    schedule = exploration["schedule"]
    exploration["schedule"] = {key: _pick(values, keep) for key, values in schedule.items()}
    exploration["generators"] = _pick(exploration["generators"], keep)
    for key in ("uniform", "random"):
        exploration[key] = fit(exploration[key], index, new["exploration"][key].shape)
    return {
        "learner": learner,
        "exploration": exploration,
        "memory": _kept_memory(old["memory"], index, keep),
        "episodes": {
            key: _pick(values, kept_worlds(keep, worlds)) for key, values in old["episodes"].items()
        },
    }


def kept_optimizer(state: dict, index: torch.Tensor, parameters: list[torch.Tensor]) -> dict:
    """An optimiser's state dict (Adam's moments ``[S, ...]`` per parameter) for the members
    ``index``, each moment cut to its parameter in ``parameters`` (the new optimiser's, in
    its order); a scalar (Adam's step count, shared) is kept."""
    return {
        "state": {
            p: {
                key: fit(value, index, parameters[p].shape) if value.dim() > 0 else value.clone()
                for key, value in moments.items()
            }
            for p, moments in state["state"].items()
        },
        "param_groups": state["param_groups"],
    }


def kept_worlds(keep: list[int], worlds: int) -> list[int]:
    """The indices of the worlds of members ``keep`` in a batch of ``worlds`` worlds a member
    (member-major)."""
    return [k * worlds + w for k in keep for w in range(worlds)]


def _kept_memory(memory: dict, index: torch.Tensor, keep: list[int]) -> dict:
    """The replay memory's state (rows ``[capacity, S, ...]``) for the members ``keep`` (the
    rows keep their widths: the new batch keeps the old observation width)."""
    storage = dict(memory["_storage"])
    entries = storage.get("_storage")
    if isinstance(entries, dict):
        kept = OrderedDict()
        for key, value in entries.items():
            kept[key] = value.index_select(1, index)
        metadata = getattr(entries, "_metadata", None)
        if metadata is not None:  # the TensorDict's batch size [capacity, S] per level
            kept._metadata = OrderedDict(
                (level, {**meta, "batch_size": torch.Size([meta["batch_size"][0], len(keep)])})
                for level, meta in metadata.items()
            )
        storage["_storage"] = kept
    sampler = dict(memory["_sampler"])
    sampler["generators"] = _pick(sampler["generators"], keep)
    return {**memory, "_storage": storage, "_sampler": sampler}


def kept_snapshot(old: dict, new: dict, keep: list[int], worlds: int = 1) -> dict:
    """The env's snapshot (:meth:`BatchedEnv.snapshot`) of the worlds of members ``keep``
    (``worlds`` a member), shaped like ``new`` (the snapshot of the env built for them)."""
    old = dict(old)
    levels = old.pop("levels", None)
    kept = _fit_tree(old, new, torch.tensor(kept_worlds(keep, worlds), dtype=torch.int64))
    if levels is not None:  # the members' level streams (their pool stays, and its numbers)
        if "members" not in levels:
            raise ValueError("a many-maps run has one member; it never shrinks")
        kept["levels"] = {"members": [levels["members"][k] for k in keep]}
    return kept
