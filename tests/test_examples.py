"""Every example runs as a user runs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    "script, expected",
    [
        ("quickstart.py", "observation width: 32"),
        ("fleet.py", "returns:"),
        ("gymnasium_view.py", "replayed optimal return 774, terminated=True"),
    ],
)
def test_example_runs(script, expected, tmp_path):
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert expected in out.stdout
