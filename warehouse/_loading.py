"""Imported first by the package: a Ctrl-C while ``python -m warehouse`` loads it ends in one
line and exit status 130, as one during a command does, not in an import's traceback.

``python -m warehouse`` imports the package before its ``__main__`` runs; ``sys.argv[0]`` is
``"-m"`` while the module is located. Only then is the handler installed, and
``warehouse.__main__`` puts the previous one back before the command runs (the installed
``warehouse`` script guards its own import, in ``warehouse_command.py``).
"""

from __future__ import annotations

import signal
import sys


def _interrupted_while_loading(signum, frame):  # pragma: no cover - exercised in a subprocess
    print("warehouse: interrupted", file=sys.stderr)
    raise SystemExit(130)  # as the command's own Ctrl-C: 128 + SIGINT


def loading_for_python_m() -> bool:
    """True while ``python -m warehouse`` imports the package before its ``__main__``."""
    argv = getattr(sys, "orig_argv", [])
    located = "-m" in argv[:-1] and argv[argv.index("-m") + 1] == "warehouse"
    return sys.argv[:1] == ["-m"] and located


#: The handler to put back once ``__main__`` has loaded the command; None when not installed.
PREVIOUS_INTERRUPT_HANDLER = None
if loading_for_python_m():
    PREVIOUS_INTERRUPT_HANDLER = signal.signal(signal.SIGINT, _interrupted_while_loading)
