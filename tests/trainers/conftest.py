"""Fixtures of the trainer tests: an in-process command line and a local Ray cluster (tiny
configs are ``tests/trainers/helpers.py``'s ``TINY``)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest


@pytest.fixture
def cli(capsys):
    """``cli(*args) -> (exit status, stdout, stderr)``: the ``warehouse`` command in-process."""
    from warehouse.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def ray_cluster():
    """A real Ray head node on this machine, 2 CPUs, started once for the tests that use
    it (all in the ``xdist_group("ray")``, so on one worker): ``HOST:PORT``. It runs as
    ``ray start --block`` in a process group of its own, and the end of the session stops
    that group only (``ray stop`` would stop every Ray cluster of this user on the machine)."""
    ray = shutil.which("ray", path=os.path.dirname(sys.executable))
    if ray is None:
        pytest.fail("Ray's command line is missing: pip install -e '.[distributed]'")
    temp = tempfile.mkdtemp(prefix="wh-rt-")  # short: Ray's socket paths must stay short
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    port = _free_port()
    head = subprocess.Popen(
        [ray, "start", "--head", "--block", "--port", str(port), "--num-cpus", "2",
         "--node-ip-address", "127.0.0.1", "--include-dashboard", "false",
         "--disable-usage-stats", "--temp-dir", temp],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True,
    )  # fmt: skip
    try:
        _wait_for_port(port, head)
        yield f"127.0.0.1:{port}"
    finally:
        _stop_group(head)
        shutil.rmtree(temp, ignore_errors=True)


def _wait_for_port(port: int, head: subprocess.Popen, timeout: float = 120.0) -> None:
    """Until the head's GCS accepts connections on ``port`` (fails if the head exits)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if head.poll() is not None:
            pytest.fail(f"ray start exited with {head.returncode}: {head.stderr.read()[-800:]}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    pytest.fail(f"the Ray head did not open port {port} in {timeout:.0f} s")


def _stop_group(head: subprocess.Popen) -> None:
    """SIGTERM to the head's process group, then, after a second's grace, SIGKILL to what is
    left of it (as ``ray stop --force`` kills a node's processes; ``ray start --block`` lets
    its node's processes outlive a SIGTERM by a minute or more)."""
    group = os.getpgid(head.pid)
    os.killpg(group, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        head.wait(timeout=1)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(group, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        head.wait(timeout=10)


@pytest.fixture
def ray_address(ray_cluster, monkeypatch) -> str:
    """The address of :func:`ray_cluster`, with ``RAY_AUTH_MODE=disabled`` set for the test
    (the cluster runs without tokens, as docs/DISTRIBUTED.md starts local clusters)."""
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    return ray_cluster
