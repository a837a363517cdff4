"""Fixtures of the trainer tests: an in-process command line and a local Ray cluster (tiny
configs are ``tests/trainers/helpers.py``'s ``TINY``)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile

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
    it (all in the ``xdist_group("ray")``, so on one worker): ``HOST:PORT``; stopped at the
    end of the session by ``ray stop --force``, which stops every Ray cluster of this user on
    the machine (Ray has no narrower stop): do not run the suite beside local Ray work."""
    ray = shutil.which("ray", path=os.path.dirname(sys.executable))
    if ray is None:
        pytest.fail("Ray's command line is missing: pip install -e '.[distributed]'")
    temp = tempfile.mkdtemp(prefix="wh-rt-")  # short: Ray's socket paths must stay short
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    address = f"127.0.0.1:{_free_port()}"
    subprocess.run(
        [ray, "start", "--head", "--port", address.split(":")[1], "--num-cpus", "2",
         "--node-ip-address", "127.0.0.1", "--include-dashboard", "false",
         "--disable-usage-stats", "--temp-dir", temp],
        check=True, capture_output=True, env=env, timeout=120,
    )  # fmt: skip
    try:
        yield address
    finally:
        subprocess.run([ray, "stop", "--force"], capture_output=True, env=env, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture
def ray_address(ray_cluster, monkeypatch) -> str:
    """The address of :func:`ray_cluster`, with ``RAY_AUTH_MODE=disabled`` set for the test
    (the cluster runs without tokens, as docs/DISTRIBUTED.md starts local clusters)."""
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    return ray_cluster
