"""Checkpoints: plain tensors and data only, written atomically, loaded with ``weights_only``.

One layout for every engine (version 3, docs/FILES.md "checkpoint.pt"), a dict of:

- ``format`` (``"warehouse-checkpoint"``), ``version`` (3);
- ``kind`` (the engine that wrote it), ``agent`` (the learner), ``config`` (every
  ``TrainConfig`` field, flat; :meth:`~trainers.config.TrainConfig.from_saved` upgrades it);
- the greedy policy: ``n_inputs`` and ``network`` (a network agent), or ``q_table`` and
  ``tried`` (the Q-table);
- ``training``: everything else the learner needs to go on (the engine's own dict: a
  Q-learner's learner, exploration, memory and episode log; an actor-critic's learner and
  episode log; the Q-table's random stream and schedule), or None in a policy-only file;
- ``worlds``: the worlds' state (the episode in progress of the PettingZoo env, or of the E
  batched worlds), or None;
- ``episodes`` (finished so far), ``unlogged`` (episodes that ended after the last logged
  one), ``wall_s``;
- the batched engine's batch: ``specs``, ``members``, ``width``.

A file of an older layout is upgraded once, as it loads (:func:`upgrade_checkpoint`, the one
upgrade path), so every reader sees this layout. Loading never unpickles code:
``torch.load(..., weights_only=True)`` refuses anything but tensors and plain containers, and
the refusal is reported as a :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import re
import time
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch

from .files import atomic_write

FORMAT = "warehouse-checkpoint"
VERSION = 3
#: The layout versions this code reads (older ones are upgraded as they load).
READS = (1, 2, 3)


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, corrupt or not ours."""


#: Test hook: seconds to pause between writing the new checkpoint and putting it in place,
#: so a test can kill a run in the middle of a checkpoint write.
PAUSE_ENV = "WAREHOUSE_CHECKPOINT_PAUSE_S"


def run_entries(kind: str, config: Any, policy: dict, training: Any, worlds: Any) -> dict:
    """The entries of the current layout that say who wrote a checkpoint and what it holds:
    ``kind``, ``agent`` and ``config`` (of ``config``, a ``TrainConfig``), the ``policy``
    entries (``n_inputs`` and ``network``, or ``q_table`` and ``tried``), ``training`` and
    ``worlds``; :func:`~trainers.engines.worlds_loop.run_worlds` adds the episode count,
    the unlogged episodes and the wall time."""
    return {
        "kind": kind,
        "agent": config.agent,
        "config": config.to_dict(),
        **policy,
        "training": training,
        "worlds": worlds,
    }


def previous_path(path: Path) -> Path:
    """Where the checkpoint before the latest one is kept (the fallback)."""
    return Path(path).with_name(Path(path).stem + ".prev" + Path(path).suffix)


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` (tensors and plain data) to ``path`` atomically.

    The new file is written and fsynced beside the old one first; then the old checkpoint
    becomes ``<name>.prev.pt`` and the new one takes its name. At every instant at least one
    complete checkpoint exists under one of the two names.
    """
    path = Path(path)
    buffer = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, **payload}, buffer)
    atomic_write(path, buffer.getvalue(), before_replace=_rotate)


def _rotate(path: Path) -> None:
    pause = float(os.environ.get(PAUSE_ENV, "0") or 0)
    if pause:
        time.sleep(pause)
    if path.exists():
        os.replace(path, previous_path(path))


def load_latest(path: Path, warn=None) -> dict[str, Any]:
    """The newest loadable checkpoint of ``path`` or, when it is missing, truncated or corrupt,
    its predecessor; ``warn`` receives one line naming what was skipped."""
    try:
        return load_checkpoint(path)
    except CheckpointError as error:
        fallback = previous_path(path)
        if not fallback.exists():
            raise
        if warn is not None:
            warn(f"{error}; falling back to {fallback}")
        return load_checkpoint(fallback)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load and check a checkpoint; raises :class:`CheckpointError` saying what is wrong."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint file")
    with contextlib.suppress(ImportError):  # older checkpoints hold TensorDicts, which
        import tensordict  # noqa: F401  (load once tensordict is imported)
    with open(path, "rb") as handle:  # torch.save writes a zip archive (a pickle before 1.6)
        head = handle.read(4)
    if head[:2] != b"PK" and head[:1] != b"\x80":
        raise CheckpointError(
            f"{path}: not a warehouse checkpoint (not a torch file: a checkpoint is the zip "
            "archive torch.save writes)"
        )
    if head[:2] == b"PK" and not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path}: not a warehouse checkpoint (truncated or corrupt zip)")
    try:
        with warnings.catch_warnings():  # torch warns about legacy pickles; we say it below
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except (IndexError, KeyError, TypeError, AttributeError) as error:  # a damaged pickle
        raise CheckpointError(
            f"{path}: not a warehouse checkpoint (corrupt: {type(error).__name__})"
        ) from None
    except pickle.UnpicklingError as error:
        if "Weights only load failed" in str(error):
            found = re.search(r"GLOBAL (\S+)", str(error))
            what = f" ({found.group(1)})" if found else ""
            raise CheckpointError(
                f"{path}: refused to load: not a warehouse checkpoint, it holds objects other "
                f"than tensors and plain data{what}"
            ) from None
        raise CheckpointError(f"{path}: not a warehouse checkpoint (not a torch file)") from None
    except (UnicodeDecodeError, EOFError, zipfile.BadZipFile) as error:
        raise CheckpointError(
            f"{path}: not a warehouse checkpoint (truncated, corrupt or not a torch file: "
            f"{type(error).__name__})"
        ) from None
    except (RuntimeError, OSError, ValueError) as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        if len(reason) > 120:
            reason = reason[:120].rsplit(" ", 1)[0] + " ..."
        raise CheckpointError(
            f"{path}: not a warehouse checkpoint (truncated or corrupt: {reason})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a warehouse checkpoint")
    if data.get("version") not in READS:
        raise CheckpointError(
            f"{path}: checkpoint version {data.get('version')!r}, this warehouse reads versions "
            f"{READS[0]} to {READS[-1]} (a newer warehouse wrote it?)"
        )
    return upgrade_checkpoint(data, path)


#: Version 1 checkpoints written before the ``"kind"`` key kept the engine kind under
#: ``"agent"``, by these names (a QMIX run's said "dqn").
OLD_KIND_NAMES = {
    "dqn": "pettingzoo",
    "dqn-batched": "batched",
    "dqn-many-maps": "many-maps",
    "tabular": "tabular",
}
#: Version 1's training state of the Q-table, at the top level.
V1_TABULAR_TRAINING = ("rng", "schedule")


def upgrade_checkpoint(data: dict[str, Any], where: str | Path) -> dict[str, Any]:
    """``data`` in the current layout (the module docstring); ``where`` names the file in an
    error. Version 1 differed by engine: the Q-learners kept their training state as
    ``parts`` (a 0.1.0 one-robot memory in flat transitions), the actor-critics as
    ``learner`` and ``episodes_log``, the Q-table as ``rng`` and ``schedule``; the worlds as
    ``world`` (the PettingZoo env) or ``env`` (batched worlds); before ``kind`` the engine
    was named in ``agent``; ``unlogged`` was the many-maps engine's alone; version 2, an
    actor-critic's generators (:func:`_upgrade_version_2`). Tensors are moved,
    never changed, so an upgraded run resumes bit-identically."""
    if data.get("version") == VERSION:
        return data
    data = dict(data)
    if data.get("version") != 2:
        data = _upgrade_version_1(data, where)
    return _upgrade_version_2(data)


def _upgrade_version_2(data: dict[str, Any]) -> dict[str, Any]:
    """Version 2 kept an actor-critic's one generator of minibatch orders as ``generator``
    and its sampled actions in torch's global generator (``torch_rng``); version 3 keeps
    both per member (``generators``, ``samplers``), so S simulations can train as a batch."""
    training = data.get("training")
    learner = training.get("learner") if isinstance(training, dict) else None
    if data.get("agent") in ("ippo", "mappo") and isinstance(learner, dict):
        learner = dict(learner)
        if "generator" in learner:
            learner["generators"] = [learner.pop("generator")]
        if "torch_rng" in learner:
            learner["samplers"] = [learner.pop("torch_rng")]
        data["training"] = {**training, "learner": learner}
    data["version"] = VERSION
    return data


def _upgrade_version_1(data: dict[str, Any], where: str | Path) -> dict[str, Any]:
    """Version 1 to version 2 (:func:`upgrade_checkpoint`'s first step)."""
    if "kind" not in data:
        old = data.get("agent")
        data["kind"] = OLD_KIND_NAMES.get(old, old) if isinstance(old, str) else old
        config = data.get("config")
        if isinstance(config, dict) and "agent" in config:
            data["agent"] = config["agent"]
    kind = data["kind"]
    if kind == "ppo" and "learner" in data:
        data["training"] = {"learner": data.pop("learner"),
                            "episodes": data.pop("episodes_log", None)}  # fmt: skip
    elif kind == "tabular" and "rng" in data:
        data["training"] = {key: data.pop(key) for key in V1_TABULAR_TRAINING if key in data}
    elif "parts" in data:
        training = dict(data.pop("parts"))
        if isinstance(training.get("memory"), dict):
            training["memory"] = _upgrade_flat_memory(training["memory"])
        data["training"] = training
    data.setdefault("training", None)
    worlds = [data.pop(key) for key in ("world", "env") if key in data]
    if len(worlds) > 1:
        raise CheckpointError(f"{where}: a version-1 checkpoint with both world and env")
    data["worlds"] = worlds[0] if worlds else None
    data.setdefault("unlogged", [])
    data["version"] = 2
    return data


#: A one-robot memory of 0.1.0 held flat transitions; their entries in a team row of n = 1.
FLAT_TO_ROW = {
    "observation": "observation",
    "action": "action",
    "next.observation": "next.observation",
    "next.reward": "next.robot_reward",
    "next.done": "next.robot_done",
    "next.terminated": "next.robot_terminated",
}


def _upgrade_flat_memory(memory: dict) -> dict:
    """A replay memory's state dict with 0.1.0's flat one-robot transitions ``[capacity, S]``
    rewritten as team rows of one robot (every entry gains the agent dimension n = 1 after
    ``[capacity, S]``); any other memory is returned as it is."""
    storage = memory.get("_storage", {})
    entries = storage.get("_storage") if isinstance(storage, dict) else None
    flat = isinstance(entries, dict) and set(entries) <= set(FLAT_TO_ROW)
    if not flat or "next.reward" not in entries:  # a fleet's team row has a team reward too
        return memory
    rows = type(entries)((FLAT_TO_ROW[key], value.unsqueeze(2)) for key, value in entries.items())
    rows._metadata = getattr(entries, "_metadata", None)  # the batch size [capacity, S]
    return {**memory, "_storage": {**storage, "_storage": rows}}
