"""The import graph of the package has floors: every import runs down (or
stays on its floor), and no module imports itself back through others.

Every module of ``mcdea_sim`` and ``mcdea_ros`` is parsed (``ast``, nothing
is imported) and each import becomes an arrow to the modules it runs: the
module named, and the packages above it whose ``__init__`` runs first (a
package the importer is inside is already running and adds no arrow).
Imports inside functions count: they are arrows all the same, only later.
An import under ``if TYPE_CHECKING:`` (for annotations only) may not run up
a floor either, but it runs nothing, so it closes no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mcdea_sim", "mcdea_ros")

#: The floors from the ground up: the module-name prefixes on each (a module
#: is on the floor of its longest prefix; ``a`` covers ``a`` and ``a.*``). A
#: module may import from its own floor and the floors below it.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ground", ("mcdea_sim.codes", "mcdea_sim.registry", "mcdea_sim.params", "mcdea_sim.device",
                "mcdea_sim.signal_layout", "mcdea_sim.signals", "mcdea_sim.ground_kernels",
                "mcdea_sim.effect_kernels", "mcdea_sim.kernel_cache", "mcdea_sim.interface",
                "mcdea_sim.sensor", "mcdea_sim.pacing", "mcdea_sim.status",
                "mcdea_sim.checks")),
    ("effects", ("mcdea_sim.effects",)),
    ("model", ("mcdea_sim.model",)),
    ("integrators", ("mcdea_sim.integrators",)),
    ("simulator", ("mcdea_sim.changes", "mcdea_sim.waveforms", "mcdea_sim.simulator", "mcdea_sim.scenes",
                   "mcdea_sim.keys", "mcdea_sim.ensemble", "mcdea_sim.outputs")),
    ("recording", ("mcdea_sim.recording",)),
    ("studies", ("mcdea_sim.analysis", "mcdea_sim.studies")),
    ("viz", ("mcdea_sim.viz",)),
    ("commands", ("mcdea_sim.commands", "mcdea_sim.cli")),
    ("ros", ("mcdea_ros",)),
)

#: Arrows known to break the rules, each with why it is there. The rules
#: below hold for every other arrow, and a test fails when one of these is
#: gone, so the list only shrinks.
KNOWN_EXCEPTIONS: dict[tuple[str, str], str] = {}


def modules() -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package) of every module of the packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            is_package = parts[-1] == "__init__"
            found[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return found


MODULES = modules()


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _type_checking_only(tree: ast.Module) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks."""
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for statement in node.body:
                inside |= {id(n) for n in ast.walk(statement)
                           if isinstance(n, (ast.Import, ast.ImportFrom))}
    return inside


def imports_of(name: str) -> dict[str, tuple[int, bool]]:
    """The modules of the packages that importing ``name`` runs: each with
    the line of its first import and whether any import of it runs (is not
    under ``TYPE_CHECKING``); the package roots left out (see
    :func:`test_the_package_roots_import_nothing`)."""
    path, is_package = MODULES[name]
    here = name if is_package else name.rpartition(".")[0]
    running = set(_ancestors(name)) | {name}
    arrows: dict[str, tuple[int, bool]] = {}

    def add(target: str, line: int, runs: bool) -> None:
        for module in [*_ancestors(target), target]:
            if module in MODULES and module not in running and module not in PACKAGES:
                first, ran = arrows.get(module, (line, False))
                arrows[module] = (first, ran or runs)

    tree = ast.parse(path.read_text(), str(path))
    annotations_only = _type_checking_only(tree)
    for node in ast.walk(tree):
        runs = id(node) not in annotations_only
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno, runs)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")[:len(here.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            add(source, node.lineno, runs)
            for alias in node.names:
                add(f"{source}.{alias.name}", node.lineno, runs)
    return arrows


#: every arrow, the known exceptions too: module -> {target: (line, runs)}
ALL_ARROWS = {name: imports_of(name) for name in MODULES}
#: the arrows the floors apply to: module -> {target: line}
GRAPH = {name: {target: line for target, (line, _) in arrows.items()
                if (name, target) not in KNOWN_EXCEPTIONS}
         for name, arrows in ALL_ARROWS.items()}
#: the arrows that run (a cycle is made of these)
RUNTIME = {name: {target: line for target, (line, runs) in arrows.items()
                  if runs and (name, target) not in KNOWN_EXCEPTIONS}
           for name, arrows in ALL_ARROWS.items()}


def floor_of(name: str) -> int | None:
    """Index in :data:`LAYERS` of the floor of ``name`` (None: on no floor)."""
    best, floor = -1, None
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > best:
                best, floor = len(prefix), index
    return floor


def where(name: str) -> str:
    return str(MODULES[name][0].relative_to(ROOT))


def test_the_graph_is_read():
    """The parse finds the arrows it should (a check of the check)."""
    assert "mcdea_sim.model" in GRAPH["mcdea_sim.simulator"]
    assert "mcdea_sim.effects.base" in GRAPH["mcdea_sim.effects.gent"]
    # ``from .integrators import stability`` runs the package's __init__ first
    assert {"mcdea_sim.integrators", "mcdea_sim.integrators.stability"} <= set(
        GRAPH["mcdea_sim.simulator"])
    # a package its module is inside adds no arrow
    assert "mcdea_sim.integrators" not in GRAPH["mcdea_sim.integrators.base"]
    # an import for annotations only is an arrow that does not run
    assert "mcdea_sim.model" in GRAPH["mcdea_sim.integrators.stability"]
    assert "mcdea_sim.model" not in RUNTIME["mcdea_sim.integrators.stability"]


@pytest.mark.parametrize("arrow", sorted(KNOWN_EXCEPTIONS), ids="->".join)
def test_each_known_exception_is_still_there(arrow):
    """An exception that is gone leaves the list (then the rules cover it)."""
    name, target = arrow
    assert name in MODULES and target in ALL_ARROWS[name], (
        f"{name} no longer imports {target}: remove it from KNOWN_EXCEPTIONS")


def test_the_package_roots_import_nothing():
    """Importing any module runs its package root first: a root that
    imported from the package would run that before every module."""
    for root in PACKAGES:
        assert GRAPH[root] == {}, f"{where(root)} imports {sorted(GRAPH[root])}"


def test_every_module_is_on_a_floor():
    homeless = [name for name in MODULES if name not in PACKAGES and floor_of(name) is None]
    assert not homeless, (f"modules on no floor: {', '.join(homeless)}; add their names to "
                          "LAYERS in tests/test_layers.py")


def test_no_import_runs_up_a_floor():
    up = []
    for name, arrows in GRAPH.items():
        if name in PACKAGES:
            continue
        floor = floor_of(name)
        for target, line in sorted(arrows.items()):
            target_floor = floor_of(target)
            if floor is not None and target_floor is not None and target_floor > floor:
                up.append(f"{where(name)}:{line}: {name} ({LAYERS[floor][0]}) imports "
                          f"{target} ({LAYERS[target_floor][0]})")
    assert not up, "imports running up a floor:\n" + "\n".join(up)


def strongly_connected(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of ``graph`` (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for start, arrows in graph.items():
        if start in index:
            continue
        work = [(start, iter(arrows))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(graph[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                components.append(sorted(component))
    return components


def test_strongly_connected_finds_a_cycle():
    """The cycle search on a graph with one cycle and a tail (a check of the check)."""
    graph = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1, "d": 1}, "d": {}}
    assert sorted(map(sorted, strongly_connected(graph))) == [["a", "b", "c"], ["d"]]


def test_no_import_cycle():
    cycles = [component for component in strongly_connected(RUNTIME) if len(component) > 1]
    lines = []
    for component in cycles:
        members = set(component)
        lines.append("cycle: " + ", ".join(
            f"{where(name)}:{line} -> {target}" for name in component
            for target, line in sorted(RUNTIME[name].items()) if target in members))
    assert not cycles, "\n".join(lines)


@pytest.mark.parametrize("lower", ["mcdea_sim.model", "mcdea_sim.effects", "mcdea_sim.codes"])
def test_the_floors_below_the_integrators_do_not_reach_them(lower):
    """What the model is built from never runs the integrators (whose
    package imports the model): no lazy loading is needed anywhere."""
    seen, todo = set(), [lower]
    while todo:
        name = todo.pop()
        for target in GRAPH[name]:
            if target not in seen:
                seen.add(target)
                todo.append(target)
    assert not {name for name in seen if name.startswith("mcdea_sim.integrators")}
