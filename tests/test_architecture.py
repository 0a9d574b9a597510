"""The package's structure: no import cycle, data flowing one way, a public API that imports.

Every import in ``biped_slide`` (module-level, inside functions, and under
``TYPE_CHECKING``) is read with the ``ast`` module.  The modules form an
acyclic graph, and each import goes down the flow of the layout:
foundations -> model -> symbolic -> convergence -> codegen -> controller ->
sim -> scenario -> analysis -> sweep -> envs -> bench -> cli (and the package's own
``__init__`` above all).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "biped_slide"

#: Layers, lowest first: a module may import from its own layer or a lower one.
LAYERS: list[tuple[str, ...]] = [
    (
        "biped_slide.version",
        "biped_slide.lazy",
        "biped_slide.references",
        "biped_slide.description",
        "biped_slide.errors",
        "biped_slide.conventions",
        "biped_slide.files",
        "biped_slide.terms",
        "biped_slide.build",
        "biped_slide.cstruct",
        "biped_slide.config",
    ),
    ("biped_slide.model",),
    ("biped_slide.symbolic",),
    ("biped_slide.convergence", "biped_slide.equations"),
    ("biped_slide.codegen", "biped_slide.providers"),
    ("biped_slide.controller",),
    ("biped_slide.sim",),
    ("biped_slide.scenario",),
    ("biped_slide.analysis",),
    ("biped_slide.sweep",),
    ("biped_slide.envs",),
    ("biped_slide.bench",),
    ("biped_slide.cli",),
]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _lazy_exports(path: Path) -> dict[str, str]:
    """A package's ``_EXPORTS`` (name -> defining module) of :func:`biped_slide.lazy.lazy_exports`, if it has one."""
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, ast.AnnAssign):
            target = node.target
        elif isinstance(node, ast.Assign):
            target = node.targets[0]
        else:
            continue
        if isinstance(target, ast.Name) and target.id == "_EXPORTS":
            return ast.literal_eval(node.value)
    return {}


_LAZY = {_module_name(p): _lazy_exports(p) for p in sorted(PACKAGE.rglob("__init__.py"))}


def _imports(path: Path, name: str, modules: set[str]) -> set[str]:
    """The package modules ``path`` imports, anywhere in its body (a lazily exported name: its defining module)."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            lazy = _LAZY.get(module, {})
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in modules else lazy.get(a.name, module)
                       for a in node.names]  # fmt: skip
        else:
            continue
        for target in targets:
            while target and target not in modules:  # ``import biped_slide.sim.terrain`` -> that module
                target = target.rpartition(".")[0]
            if target.startswith("biped_slide") and target != name:
                out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    names = set(modules)
    return {name: _imports(path, name, names) for name, path in modules.items()}


def _layer(module: str) -> int:
    if module == "biped_slide":
        return len(LAYERS)
    for k, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return k
    raise AssertionError(f"module {module} is in no layer of tests/test_architecture.py")


def test_no_import_cycle() -> None:
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt) :] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_every_import_goes_down_the_flow() -> None:
    graph = _graph()
    upward = [(a, b) for a, deps in graph.items() for b in deps if _layer(b) > _layer(a)]
    assert not upward, "imports against the data flow: " + ", ".join(f"{a} -> {b}" for a, b in sorted(upward))


def test_the_graph_sees_function_level_and_lazy_imports() -> None:
    graph = _graph()
    assert "biped_slide.controller.balance" in graph["biped_slide.scenario"]  # from biped_slide.controller import ...
    assert "biped_slide.analysis.video" in graph["biped_slide.analysis.report"]  # imported inside simulate()
    assert "biped_slide.sim.pybullet_world" in graph["biped_slide.scenario"]  # inside make_engine()


def test_public_api_imports_in_a_fresh_interpreter() -> None:
    code = (
        "from biped_slide import BipedModel, BalanceController, ConvergenceEquation, load_scenario, run_scenario\n"
        "import biped_slide\n"
        "missing = [n for n in biped_slide.__all__ if not hasattr(biped_slide, n)]\n"
        "assert not missing, missing\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_import_biped_slide_alone_is_cheap() -> None:
    code = (
        "import sys, biped_slide\n"
        "print([m for m in ('casadi', 'pinocchio', 'pybullet', 'proxsuite') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]"


def test_unknown_name_is_an_attribute_error() -> None:
    import biped_slide

    with pytest.raises(AttributeError, match="no attribute 'Walker'"):
        biped_slide.Walker  # noqa: B018


def test_every_package_is_listed_for_the_wheel() -> None:
    import tomllib

    pyproject = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {_module_name(p) for p in PACKAGE.rglob("__init__.py")}
    assert set(pyproject["packages"]) == folders | {"biped_slide.robots"}
    assert pyproject["package-dir"] == {"biped_slide.robots": "urdf"}
    robots = PACKAGE.parent / "urdf"
    assert sorted(p.stem for p in robots.glob("*.toml")) == sorted(p.stem for p in robots.glob("*.urdf"))
