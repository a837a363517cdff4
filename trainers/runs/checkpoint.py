"""Checkpoints: plain tensors and data only, written atomically, loaded with ``weights_only``.

A checkpoint is a dict ``{"format": "warehouse-checkpoint", "version": 1, "agent": ...,
"config": {...}, ...}``. Loading never unpickles code: ``torch.load(..., weights_only=True)``
refuses anything but tensors and plain containers, and the refusal is reported as a
:class:`CheckpointError` naming the file.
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
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, corrupt or not ours."""


#: Test hook: seconds to pause between writing the new checkpoint and putting it in place,
#: so a test can kill a run in the middle of a checkpoint write.
PAUSE_ENV = "WAREHOUSE_CHECKPOINT_PAUSE_S"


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
    if data.get("version") != VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {data.get('version')!r}, this warehouse reads {VERSION}"
        )
    return data
