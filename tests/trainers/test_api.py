"""The trainers package's public names."""

from __future__ import annotations

import subprocess
import sys


def test_trainers_lists_and_loads_its_lazy_names():
    code = (
        "import sys, trainers; assert 'torch' not in sys.modules; "
        "names = dir(trainers); "
        "assert {'train', 'resume', 'TrainResult', 'load_agent', 'LoadedAgent'} <= set(names); "
        "assert callable(trainers.resume) and isinstance(trainers.LoadedAgent, type); "
        "assert 'torch' in sys.modules"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
