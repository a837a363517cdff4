"""The processes of a local pool of simulation workers (``reproduce --jobs``, the
generalisation suite)."""

from __future__ import annotations

import multiprocessing
import signal
import threading
from multiprocessing.context import BaseContext

#: What every worker imports before its first task: the engines, torch and TorchRL.
PRELOAD = ["trainers.engines.batched", "trainers.training"]


def worker_context() -> BaseContext:
    """``forkserver`` where the platform has it: each worker is forked from one server
    process that imported :data:`PRELOAD` once, so a worker starts in milliseconds instead
    of importing torch and TorchRL again (seconds each). The server is single-threaded and
    computes nothing, so forking from it is safe. Elsewhere (Windows) ``spawn``.

    The server starts here, with Ctrl-C ignored: a Ctrl-C on the terminal reaches every
    process of the group, and the command alone handles it (its pool then terminates the
    workers, which ignore it too). The server keeps the environment variables of its start
    for every later pool of this process."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    from multiprocessing import forkserver

    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            forkserver.ensure_running()
        finally:
            signal.signal(signal.SIGINT, previous)
    return context
