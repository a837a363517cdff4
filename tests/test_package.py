"""Packaging promises: the world imports without torch; the public names exist."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import warehouse


def test_import_warehouse_does_not_import_torch_or_rendering():
    code = (
        "import sys, warehouse, warehouse.cli;"
        "env = warehouse.parallel_env(); env.reset(); env.step({'robot_0': 1});"
        "bad = [m for m in ('torch', 'torchrl', 'matplotlib', 'pygame') if m in sys.modules];"
        "print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_rule_modules_import_no_adapter_torch_or_rendering_library():
    """The world's rules are pure: only numpy and the standard library."""
    package = Path(warehouse.__file__).parent
    forbidden = {"pettingzoo", "gymnasium", "torch", "torchrl", "matplotlib", "pygame"}
    for module in ("types", "maps", "rules", "tables", "solver", "render"):
        tree = ast.parse((package / f"{module}.py").read_text())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split(".")[0])
        if module == "render":
            imported.discard("matplotlib")  # imported lazily inside Window only
            assert (
                "import matplotlib"
                not in (package / "render.py").read_text().split("class Window")[0]
            )
        assert not imported & forbidden, (module, imported & forbidden)


def test_public_api():
    for name in (
        "parallel_env",
        "env",
        "load_map",
        "MapError",
        "solve",
        "classify",
        "UP",
        "DOWN",
        "LEFT",
        "RIGHT",
        "Rewards",
        "ObservationConfig",
        "TaskResult",
    ):
        assert hasattr(warehouse, name)
    assert issubclass(warehouse.MapError, ValueError)


def test_ci_runs_the_readme_test_command():
    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text()
    blocks = [b.split("```", 1)[0].strip() for b in readme.split("```bash\n")[1:3]]
    assert len(blocks) == 2 and "pytest" in blocks[1]
    assert blocks[1] in (root / ".ci" / "run").read_text().splitlines()
