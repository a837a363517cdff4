"""The local pool of simulation workers (``reproduce --jobs``, the generalisation suite)."""

from __future__ import annotations

import multiprocessing
import signal
import threading
from multiprocessing.context import BaseContext
from multiprocessing.pool import Pool


def spawn_context() -> BaseContext:
    """Fresh interpreters (``spawn``): a forked copy of a process that runs torch is unsafe,
    and a fork server that imports torch once starts the workers of one command later, not
    sooner (its import is as long as theirs, which run side by side)."""
    return multiprocessing.get_context("spawn")


def worker_pool(processes: int, **kwargs) -> Pool:
    """A pool of ``processes`` spawned workers that ignore Ctrl-C: the terminal sends it to
    every process of the group, and the command alone handles it (leaving the pool, which
    terminates the workers). A worker that took it mid-start printed a traceback."""
    context = spawn_context()
    if threading.current_thread() is not threading.main_thread():
        return context.Pool(processes, **kwargs)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited by the workers
    try:
        return context.Pool(processes, **kwargs)
    finally:
        signal.signal(signal.SIGINT, previous)
