"""The trainers' error for a bad setting, at the bottom of the package so that every module
(the config, its presets, the files it reads) can raise it without importing the others, and
the one check of an optional dependency that a setting needs."""

from __future__ import annotations

import importlib.util


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the field."""


class Interrupted(KeyboardInterrupt):
    """A Ctrl-C during a run, with ``hint``: how to go on (the command line prints it)."""

    def __init__(self, hint: str) -> None:
        super().__init__(hint)
        self.hint = hint


def resume_hint(path) -> str:
    """The command that resumes the run at ``path`` from its last checkpoint."""
    return f"resume with: warehouse train --resume {path}"


def require_tensorboard(setting: str = "tensorboard = true") -> None:
    """Raise :class:`ConfigError` naming ``setting`` when the tensorboard package is missing."""
    if importlib.util.find_spec("tensorboard") is None:
        raise ConfigError(f"{setting} needs the tensorboard package: pip install tensorboard")


__all__ = ["ConfigError", "Interrupted", "require_tensorboard", "resume_hint"]
