"""Packaging promises: the world is the bottom layer (it imports neither trainers nor torch);
the public names exist."""

from __future__ import annotations

import ast
import functools
import inspect
import pydoc
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import warehouse

PACKAGE = Path(warehouse.__file__).resolve().parent


def test_import_warehouse_imports_neither_trainers_nor_torch():
    """In a fresh interpreter, ``import warehouse`` loads no module of the layers above."""
    code = "import warehouse, sys; print('trainers' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def trainers_imports(source: str) -> list[int]:
    """Line numbers of the statements in ``source`` that import ``trainers`` or a submodule,
    wherever they stand (module level, inside functions, under ``if``)."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        else:
            continue
        if any(name.split(".")[0] == "trainers" for name in names):
            lines.append(node.lineno)
    return lines


def test_no_module_of_warehouse_imports_trainers():
    """The world never depends on the trainers, not even lazily: every module of warehouse/
    is parsed and every import statement looked at."""
    offenders = {
        str(path.relative_to(PACKAGE)): lines
        for path in sorted(PACKAGE.rglob("*.py"))
        if (lines := trainers_imports(path.read_text()))
    }
    assert offenders == {}


@pytest.mark.parametrize(
    "source, found",
    [
        ("import trainers", [1]),
        ("import os, trainers.cli", [1]),
        ("from trainers import cli", [1]),
        ("from trainers.cli import register", [1]),
        ("def f():\n    if True:\n        import trainers", [3]),
        ("from . import trainers_like\nimport trainers_extra\nfrom .trainers import x", []),
    ],
)
def test_the_import_check_finds_every_form(source, found):
    assert trainers_imports(source) == found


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
    package = PACKAGE
    forbidden = {"pettingzoo", "gymnasium", "torch", "torchrl", "matplotlib", "pygame"}
    for module in ("types", "maps", "rules", "tables", "solver", "fleet_solver", "render"):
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
        "raw_env",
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
        "Action",
        "N_ACTIONS",
    ):
        assert hasattr(warehouse, name)
    assert issubclass(warehouse.MapError, ValueError)
    assert warehouse.N_ACTIONS == 4 and len(warehouse.Action) == len(warehouse.ACTION_NAMES) == 5
    assert warehouse.n_actions("step") == 4 and warehouse.n_actions("action") == 5
    assert warehouse.COLLECT == 4 and warehouse.ACTION_NAMES[warehouse.COLLECT] == "collect"
    assert (warehouse.UP, warehouse.DOWN, warehouse.LEFT, warehouse.RIGHT) == (0, 1, 2, 3)
    assert warehouse.UP is warehouse.Action.UP and warehouse.ACTION_NAMES[warehouse.LEFT] == "left"


FACTORIES = ("parallel_env", "raw_env", "env")


@pytest.mark.parametrize("name", FACTORIES)
def test_factories_show_the_env_parameters(name):
    """``help(warehouse.parallel_env)`` shows real parameters: exactly those of
    ``WarehouseEnv.__init__``, keyword by keyword, with the same defaults."""
    factory = getattr(warehouse, name)
    expected = list(inspect.signature(warehouse.WarehouseEnv.__init__).parameters.values())[1:]
    parameters = list(inspect.signature(factory).parameters.values())
    assert [(p.name, p.default, p.kind) for p in parameters] == [
        (p.name, p.default, p.kind) for p in expected
    ]
    assert "max_cycles" in {p.name for p in parameters} and "finished" in {
        p.name for p in parameters
    }


@pytest.mark.parametrize("name", FACTORIES)
def test_factories_are_documented_in_minigrids_sections(name):
    text = pydoc.render_doc(getattr(warehouse, name), renderer=pydoc.plaintext)
    assert "map: 'str | Layout | None' = None" in text.splitlines()[2], "the signature"
    for section in (
        "Description",
        "Action Space",
        "Observation",
        "Rewards",
        "Starting State",
        "Episode End",
        "Arguments",
        "Registered Configurations",
        "Version History",
    ):
        assert f"\n    {section}\n    {'-' * len(section)}\n" in text, section
    for fact in ("Eq. 3.1", "terminated", "truncated", "warehouse_v2", warehouse.ENV_ID, "bump"):
        assert fact in text
    for argument in inspect.signature(warehouse.WarehouseEnv.__init__).parameters:
        if argument != "self":
            assert f"\n    {argument}" in text, f"argument {argument} is described"
    for map_name in warehouse.bundled_maps():
        assert f"| {map_name} " in text, f"{map_name} is listed"


def test_the_documented_observation_lengths_hold():
    doc = warehouse.WarehouseEnv.__doc__
    assert "32 on ``simple_3``, 42 on ``fleet_3``" in doc
    assert warehouse.parallel_env(map="simple_3").observation_space("robot_0").shape == (32,)
    assert warehouse.parallel_env(map="fleet_3").observation_space("robot_0").shape == (42,)


def test_raw_env_is_the_unwrapped_parallel_env():
    from pettingzoo import AECEnv, ParallelEnv

    raw = warehouse.raw_env(map="fleet_3", vision=5)
    assert isinstance(raw, warehouse.WarehouseEnv) and isinstance(raw, ParallelEnv)
    assert raw.unwrapped is raw and raw.observation_space("robot_0").shape == (4 * 25 + 4 + 2,)
    aec = warehouse.env(map="fleet_3", finished="stay", max_cycles=9)
    assert isinstance(aec, AECEnv)
    assert aec.unwrapped.finished == "stay" and aec.unwrapped.max_steps == 9
    assert "raw_env" in warehouse.__all__


def test_pettingzoo_style_version_modules():
    """v2 is the package's functions; v1 and v0 keep v1's ``state()`` (every robot's
    observation concatenated) and otherwise build the same env."""
    from warehouse import warehouse_v0, warehouse_v1, warehouse_v2

    assert warehouse_v2.raw_env is warehouse.raw_env
    for module, state in ((warehouse_v0, "observations"), (warehouse_v1, "observations"),
                          (warehouse_v2, "world")):  # fmt: skip
        env = module.parallel_env(map="fleet_3")
        assert env.metadata["name"] == "warehouse_v2" and len(env.possible_agents) == 3
        assert env.state_mode == state and module.raw_env(map="fleet_3").state_mode == state
        assert module.env(map="simple_3").possible_agents == ["robot_0"]
        obs, _ = env.reset(seed=0)
        expected = np.concatenate(list(obs.values())) if state == "observations" else None
        if expected is not None:
            assert np.array_equal(env.state(), expected)
    assert warehouse_v1.parallel_env(map="fleet_3", state="world").state_mode == "world"


def test_two_human_windows_in_one_process(monkeypatch):
    """A second render_mode="human" env (and one after ``del``) opens its own figure."""
    pytest.importorskip("matplotlib")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    from warehouse.render import NoDisplayWarning

    first = warehouse.parallel_env(map="simple_3", render_mode="human")
    second = warehouse.parallel_env(map="simple_3", render_mode="human")
    with pytest.warns(NoDisplayWarning, match="shows nothing: matplotlib's backend is 'agg'"):
        first.reset(seed=0)  # Agg draws to no screen: said, not silent
    second.reset(seed=0)
    figures = {first._viewer._figure, second._viewer._figure}
    assert len(figures) == 2  # each env its own figure
    first.close()
    del first
    third = warehouse.parallel_env(map="simple_3", render_mode="human")
    third.reset(seed=0)
    third.step({"robot_0": warehouse.RIGHT})
    assert third._viewer._figure not in figures and second._viewer._figure in figures
    second.close()
    third.close()


def _package_imports(package: str, root=None) -> dict[str, set[str]]:
    """Module -> the modules of ``package`` it imports (dotted names inside the package,
    sub-packages included), function-local imports counted: a local import hides a circle, it
    does not remove one. Every form counts: ``from . import x``, ``from .x import y``,
    ``import package.x.y`` and a string naming a module that ``importlib`` loads later
    (``"package.x.y"`` or ``"package.x.y:function"``). Package ``__init__`` files are not
    counted as targets."""
    from pathlib import Path

    root = root or Path(warehouse.__file__).resolve().parent.parent / package
    modules = {}
    for path in root.rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] != "__init__":
            modules[".".join(parts)] = path
    edges: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        here = name.split(".")[:-1]  # the module's own sub-package
        for node in ast.walk(ast.parse(path.read_text())):
            dotted = []  # import package.x.y, and strings naming a module
            if isinstance(node, ast.Import):
                dotted = [alias.name for alias in node.names]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                dotted = [node.value.split(":")[0]]
            for target in dotted:
                parts = target.split(".")
                inside = ".".join(parts[1:])
                if parts[0] != package or inside not in modules or inside == name:
                    continue  # a module naming itself is no circle
                if isinstance(node, ast.Constant) and _is_program(modules[inside]):
                    continue  # named to run as its own process (python -m), not imported
                edges[name].add(inside)
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                base = here[: len(here) - (node.level - 1)] if node.level > 1 else here
                stem = [*base, *(node.module.split(".") if node.module else [])]
            elif (node.module or "").split(".")[0] == package:
                stem = node.module.split(".")[1:]
            else:
                continue
            for alias in node.names:  # "from . import rules" names a module; else the stem
                for candidate in (".".join([*stem, alias.name]), ".".join(stem)):
                    if candidate in modules:
                        edges[name].add(candidate)
                        break
    return edges


@functools.cache
def _is_program(path) -> bool:
    """Whether the module at ``path`` runs as a program (read once per file)."""
    return '__name__ == "__main__"' in path.read_text()


def _circle(edges: dict[str, set[str]]) -> list[str] | None:
    seen: dict[str, int] = {}

    def visit(module: str, path: list[str]) -> list[str] | None:
        if seen.get(module) == 1:
            return [*path, module]
        if seen.get(module) == 2:
            return None
        seen[module] = 1
        for target in sorted(edges[module]):
            found = visit(target, [*path, module])
            if found:
                return found
        seen[module] = 2
        return None

    for module in sorted(edges):
        found = visit(module, [])
        if found:
            return found
    return None


def test_the_circle_walk_reads_every_import_form(tmp_path):
    """``import pkg.x``, ``from .x import y`` and a module named in a string (``"pkg.x"``,
    ``"pkg.x:function"``) are edges of the walk; a module named to run as a program
    (``python -m``) is not; in a package written here and in the trainers' engine registry."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "def f():\n    import pkg.b\n",
        "b.py": "LOADS = 'pkg.sub.c:main'\n",
        "sub/__init__.py": "",
        "sub/c.py": "from ..d import x\n",
        "d.py": "RUNS = 'pkg.prog'\n",
        "prog.py": 'from . import a\nif __name__ == "__main__":\n    pass\n',
    }
    for name, text in files.items():
        (root / name).write_text(text)
    edges = _package_imports("pkg", root)
    assert edges == {"a": {"b"}, "b": {"sub.c"}, "sub.c": {"d"}, "d": set(), "prog": {"a"}}
    assert _circle(edges) is None
    (root / "d.py").write_text("import pkg.a\n")
    assert _circle(_package_imports("pkg", root)) == ["a", "b", "sub.c", "d", "a"]
    assert "engines.pettingzoo" in _package_imports("trainers")["kinds"]


@pytest.mark.parametrize("package", ["warehouse", "trainers"])
def test_no_import_circle(package):
    edges = _package_imports(package)
    assert len(edges) > 10 and any(edges.values())  # the walk reads real modules
    circle = _circle(edges)
    assert circle is None, "import circle: " + " -> ".join(circle or [])


def test_every_noqa_names_a_rule_the_linter_checks():
    """A ``# noqa: CODE`` for a rule ruff is not asked to check hides nothing and misleads."""
    import re

    try:
        import tomllib
    except ImportError:  # Python 3.10: the tomli backport the package depends on there
        import tomli as tomllib

    root = Path(__file__).resolve().parents[2]
    selected = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["ruff"]["lint"][
        "select"
    ]
    bad = []
    for folder in ("warehouse", "trainers", "tests", "benchmarks", "examples"):
        for path in (root / folder).rglob("*.py"):
            for n, line in enumerate(path.read_text().splitlines(), 1):
                for code in re.findall(r"noqa: ?([A-Z]+[0-9]+)", line):
                    if not any(code.startswith(prefix) for prefix in selected):
                        bad.append(f"{path.relative_to(root)}:{n}: {code}")
    assert not bad, bad
