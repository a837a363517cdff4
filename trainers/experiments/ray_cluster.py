"""Work on Ray, for ``warehouse sweep`` and ``warehouse reproduce --address``: one way to
start a driver, reach a cluster and give up on one.

Ray reads its settings when it is imported, so the work runs in a driver of its own, a fresh
interpreter (``python -m MODULE OUT [--address A] [--cpus N]``): the caller's process, which
may have imported Ray through TorchRL, keeps no Ray state. The driver calls :func:`connect`,
prints :data:`CONNECTED` once the cluster answers, then one line per finished piece of work,
which :func:`run_driver` hands to the caller's ``progress``. The wait for the cluster is
bounded (:data:`CONNECT_TIMEOUT_S`): an unreachable address once hung ``ray.init`` for 10
minutes.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from ..errors import ConfigError
from ..runs.files import write_json

NO_CLUSTER = 3  # a driver's exit status when no cluster can be reached


class ClusterFailure(RuntimeError):
    """The Ray driver stopped with an error while the work ran: the cluster failed under it
    (a raylet died, a node was lost) or a task raised. What had finished is kept, so the
    same command goes on from there; the message is one line, the driver's last."""


#: A driver's first line once ``ray.init`` has returned (not shown to the user).
CONNECTED = "ray driver: connected"
#: Seconds the caller waits for its driver to start or reach a cluster before giving up;
#: ``WAREHOUSE_RAY_CONNECT_S`` overrides it.
CONNECT_TIMEOUT_S = 120.0
#: The longest path Ray puts under its temp folder (``ray/_private/node.py``): a session
#: folder named by the date to the microsecond and the driver's pid (up to 7 digits on Linux),
#: then its plasma store's socket, with an index if that name is taken.
RAY_SOCKET_TAIL = len("/session_2026-12-21_17-46-34_193222_4194304/sockets/plasma_store.1")
#: The longest temp folder whose sockets fit: Unix socket paths hold at most 107 bytes on
#: Linux and 103 on macOS (Ray's own ``validate_socket_filepath``).
MAX_RAY_TEMP = 103 - RAY_SOCKET_TAIL
#: The tasks a reproduction's driver runs (:mod:`.ray_tasks`), written into its folder.
TASKS_FILE = "ray-tasks.json"


def install_hint(command: str) -> str:
    return f"{command} needs Ray: pip install -e '.[distributed]'"


def ray_available() -> bool:
    try:
        return importlib.util.find_spec("ray") is not None
    except (ImportError, ValueError, AttributeError):
        return False


#: The short temporary folders this process made for a private cluster (:func:`disconnect`
#: removes them).
_FALLBACKS: list[str] = []


def ray_temp_dir(out: Path) -> str:
    """A private local cluster's temporary folder: ``out/.ray`` when its path is short
    enough for Ray's sockets, else a fresh folder under the system's temporary one, which
    :func:`disconnect` removes."""
    inside = (out / ".ray").resolve()
    if len(str(inside).encode()) <= MAX_RAY_TEMP:
        inside.mkdir(parents=True, exist_ok=True)
        return str(inside)
    temp = tempfile.mkdtemp(prefix="wh-ray-")  # a deep --out would overflow Ray's socket paths
    _FALLBACKS.append(temp)
    return temp


def disconnect() -> None:
    """In a driver: shut Ray down (a private cluster's processes with it), then remove the
    short temporary folder that cluster used instead of ``out/.ray``, if it used one (Ray's
    own exit hook would run only after any of ours, so this is done here)."""
    import ray

    ray.shutdown()
    while _FALLBACKS:
        shutil.rmtree(_FALLBACKS.pop(), ignore_errors=True)


#: The sentence of Ray's token-authentication refusal that says what to do when the cluster
#: runs without tokens (docs/DISTRIBUTED.md starts local clusters that way).
AUTH_HINT = "If the cluster was started with RAY_AUTH_MODE=disabled"


def one_line(error: BaseException, limit: int = 200) -> str:
    """Ray's reason for not connecting, as one line of at most about ``limit`` characters: its
    first line, cut at a word; for the token-authentication refusal, its first sentence and
    the sentence that names ``RAY_AUTH_MODE``."""
    text = str(error).strip()
    if not text:
        return type(error).__name__
    if AUTH_HINT in text:
        first = text.split(". ")[0]
        hint = text[text.index(AUTH_HINT) :].split(". ")[0].rstrip(".")
        return f"{first}. {hint}."
    line = text.splitlines()[0]
    return line if len(line) <= limit else line[:limit].rsplit(" ", 1)[0] + " ..."


def connect(out: Path, address: str | None, cpus: int | None) -> bool:
    """In a driver: join the cluster at ``address``, or start a private local one (``cpus``
    CPUs, no dashboard, bound to the loopback address, its files under ``out``). On failure
    prints one line on stderr and returns False."""
    import logging

    import ray

    # Ray warns that token authentication is off; on the private loopback cluster nothing
    # else can reach it (docs/DISTRIBUTED.md), so the warning is noise.
    logging.getLogger("ray").setLevel(logging.ERROR)
    try:
        if address:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        else:
            ray.init(
                num_cpus=cpus or os.cpu_count(),
                include_dashboard=False,
                _node_ip_address="127.0.0.1",
                _temp_dir=ray_temp_dir(out),
                log_to_driver=False,
                configure_logging=False,
            )
    except Exception as error:  # any failure to reach a cluster is one line
        disconnect()
        where = f"at {address}" if address else "locally"
        print(f"cannot start or reach a Ray cluster {where}: {one_line(error)}", file=sys.stderr)
        return False
    print(CONNECTED, flush=True)  # the caller stops waiting for the cluster here
    return True


def run_driver(
    module: str,
    out: Path,
    address: str | None,
    cpus: int | None,
    progress: Callable[[str], None],
) -> None:
    """Run the driver ``python -m module out`` and hand each line it prints to ``progress``.
    Raises :class:`ConfigError` (one line) when no cluster answers in time or at all,
    ``KeyboardInterrupt`` when the driver was interrupted (Ctrl-C reaches it too; it shuts
    Ray down) and :class:`ClusterFailure` when it failed otherwise."""
    env = dict(os.environ)
    if not address:
        # A private cluster bound to the loopback address needs no token (Ray would
        # otherwise keep one in ~/.ray).
        env.setdefault("RAY_AUTH_MODE", "disabled")
    command = [sys.executable, "-m", module, str(out)]
    command += ["--address", address] if address else []
    command += ["--cpus", str(cpus)] if cpus else []
    with subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    ) as driver:
        try:
            limit = float(os.environ.get("WAREHOUSE_RAY_CONNECT_S", CONNECT_TIMEOUT_S))
            answered, first = _connected(driver, limit)
            if first:
                progress(first)
            if not answered:
                driver.kill()
                driver.wait()
                where = f"at {address}" if address else "locally"
                raise ConfigError(
                    f"cannot start or reach a Ray cluster {where}: no answer within "
                    f"{limit:g} s" + (" (start one with 'ray start --head')" if address else "")
                )
            for line in driver.stdout:
                progress(line.rstrip("\n"))
            errors = driver.stderr.read()
        except KeyboardInterrupt:
            try:  # let the driver shut Ray down, quietly
                driver.wait(timeout=30)
            except (subprocess.TimeoutExpired, KeyboardInterrupt):
                driver.kill()
            raise KeyboardInterrupt from None
    if driver.returncode == 130:
        raise KeyboardInterrupt
    last = errors.strip().splitlines()[-1] if errors.strip() else ""
    if driver.returncode == NO_CLUSTER:
        raise ConfigError(last + (" (start one with 'ray start --head')" if address else ""))
    if driver.returncode != 0:
        raise ClusterFailure(
            f"the Ray driver stopped with status {driver.returncode}: {last}".rstrip(": ")
        )


def run_tasks(
    command: str,
    tasks: list[dict],
    out: Path,
    address: str,
    on_result: Callable[[dict], None],
) -> None:
    """Run ``tasks`` (each ``{"function": "module:name", "args": [...]}``, JSON) as Ray tasks
    on the cluster at ``address`` through the driver :mod:`.ray_tasks`; ``on_result``
    receives each finished task's result (a dict), in the order they finish. ``out`` must be
    a folder every node of the cluster reads and writes."""
    if not ray_available():
        raise ConfigError(install_hint(command))
    out = Path(out).resolve()  # the cluster's workers do not start in this folder
    write_json(out / TASKS_FILE, tasks)

    def on_line(line: str) -> None:
        try:
            result = json.loads(line)
        except json.JSONDecodeError:
            result = None
        if isinstance(result, dict):
            on_result(result)
        elif line:
            print(line, file=sys.stderr, flush=True)

    run_driver("trainers.experiments.ray_tasks", out, address, None, on_line)
    (out / TASKS_FILE).unlink(missing_ok=True)  # done: the folder holds what it always does


def _connected(driver: subprocess.Popen, limit: float) -> tuple[bool, str | None]:
    """Wait at most ``limit`` seconds for the driver's first line: ``(answered, line)``, the
    line None when it is :data:`CONNECTED` (or the driver exited, having said why on stderr);
    ``(False, None)`` when nothing came (the driver is then still waiting on Ray)."""
    import select

    deadline = time.monotonic() + limit
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return False, None
        ready, _, _ = select.select([driver.stdout], [], [], min(left, 1.0))
        if ready:
            line = driver.stdout.readline().rstrip("\n")
            return True, (None if line in ("", CONNECTED) else line)
        if driver.poll() is not None:
            return True, None


def driver_main(drive: Callable[[Path, str | None, int | None], int]) -> None:
    """A driver module's ``__main__``: parse ``OUT [--address A] [--cpus N]``, run
    ``drive(out, address, cpus)`` and exit with its status (130 on Ctrl-C, quietly)."""
    import argparse
    import signal

    parser = argparse.ArgumentParser(description="A Ray driver of warehouse (internal).")
    parser.add_argument("out")
    parser.add_argument("--address")
    parser.add_argument("--cpus", type=int)
    options = parser.parse_args()
    try:
        code = drive(Path(options.out), options.address, options.cpus)
    except KeyboardInterrupt:
        code = 130
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not print a traceback
    sys.exit(code)


__all__ = [
    "CONNECTED",
    "ClusterFailure",
    "CONNECT_TIMEOUT_S",
    "NO_CLUSTER",
    "connect",
    "disconnect",
    "driver_main",
    "install_hint",
    "ray_available",
    "ray_temp_dir",
    "run_driver",
    "run_tasks",
]
