"""The house is checked: dependencies point one way, and the pure layers
import no pydrake.

The import graph is derived from the source (every ``import`` statement in
every module of the package, at module level or inside a function, so a
local import cannot hide a cycle). The layers, bottom to top:

1. **geometry**: polygons, shapes, angles, random streams, the names of
   controllers and neighbourhoods, file writing, the scenario schema they
   describe, and its obstacles over time;
2. **planning and mechanics**: C-space, search, planners; quasi-static
   pushing and its supports;
3. **control**: actions, controllers, local context, the episode's rules;
4. **sim**: the Drake world and systems, the diagram, episodes;
5. **faces**: the command line and the package's own entry points.

A module may import modules of its own layer or below, never above; no
modules import each other in a circle; layers 1-3 import no pydrake.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

PACKAGE = Path(__file__).resolve().parent.parent / "drake_push"
#: Module-name prefixes of each layer, bottom first. A module of the
#: package's top level must be placed here by hand (a subpackage's modules
#: are placed by their package).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("geometry", ("drake_push.polygon", "drake_push.shapes", "drake_push.angles",
                  "drake_push.streams", "drake_push.registry", "drake_push.files",
                  "drake_push.scenario", "drake_push.world_changes", "drake_push.catalogue",
                  "drake_push.onetime")),
    ("planning and mechanics", ("drake_push.planning", "drake_push.mechanics")),
    ("control", ("drake_push.control",)),
    ("sim", ("drake_push.sim",)),
    ("faces", ("drake_push.cli", "drake_push.__main__", "drake_push.evaluation", "drake_push")),
)  # fmt: skip
PURE_LAYERS = ("geometry", "planning and mechanics", "control")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer_of(module: str) -> int:
    """Index of ``module``'s layer: its longest matching prefix."""
    best, best_length = None, -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_length:
                best, best_length = index, len(prefix)
    if best is None:
        raise AssertionError(f"{module} is in no layer: place it in tests/test_layers.py LAYERS")
    return best


def imports_of(path: Path) -> tuple[set[str], set[str]]:
    """The package's modules ``path`` imports, and the top-level names of
    the other packages it imports."""
    tree = ast.parse(path.read_text(), str(path))
    own, others = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}: relative import; write drake_push.… in full")
            base = node.module or ""
            # ``from drake_push.control import records`` imports a module.
            names = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base
                for alias in node.names
            ]
        else:
            continue
        for name in names:
            if name.split(".")[0] == "drake_push":
                while name not in MODULES:  # ``import drake_push.a.b`` names module a.b
                    name = name.rsplit(".", 1)[0]
                own.add(name)
            else:
                others.add(name.split(".")[0])
    return own, others


GRAPH = {name: imports_of(path) for name, path in MODULES.items()}


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_imports_a_layer_above_its_own(module):
    own = layer_of(module)
    above = sorted(m for m in GRAPH[module][0] if layer_of(m) > own)
    assert not above, f"{module} ({LAYERS[own][0]}) imports {above} from above"


def test_there_are_no_import_cycles():
    """Tarjan's strongly connected components of the import graph: each
    must be a single module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for target in GRAPH[module][0] - {module}:
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in on_stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == module:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in GRAPH:
        if module not in index:
            visit(module)
    assert not cycles, f"modules importing each other in a circle: {cycles}"


@pytest.mark.parametrize(
    "module", sorted(m for m in MODULES if LAYERS[layer_of(m)][0] in PURE_LAYERS)
)
def test_the_pure_layers_name_no_pydrake(module):
    assert "pydrake" not in GRAPH[module][1], f"{module} imports pydrake"


def test_importing_every_pure_module_loads_no_pydrake():
    """What the source says, checked at run time too (a third-party package
    could pull pydrake in): one fresh interpreter imports them all."""
    pure = sorted(m for m in MODULES if LAYERS[layer_of(m)][0] in PURE_LAYERS)
    code = (
        f"import importlib, sys\nfor m in {pure!r}: importlib.import_module(m)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'pydrake')\n"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert completed.returncode == 0, completed.stdout + completed.stderr


def test_the_layer_test_sees_the_package():
    """Not vacuous: the graph has the modules and edges it must have."""
    assert {"drake_push.sim.diagram", "drake_push.control.monitor", "drake_push.scenario"} <= set(
        MODULES
    )
    assert "drake_push.control.monitor" in GRAPH["drake_push.sim.episode_monitor"][0]
    assert "pydrake" in GRAPH["drake_push.sim.world"][1]
    assert layer_of("drake_push.sim.world") > layer_of("drake_push.control.context")
