"""The import rule of docs/architecture.md, checked on the source: layers point one way, parts of
one layer never import each other (the simulator and the bridge meet only on the wire), and no
module imports itself back through others. Lazy imports inside functions count as much as those
at the top: an import that runs later is still a dependency."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

from helpers import ROOT

#: Lowest first. A part imports parts of lower layers only; the parts of one layer are
#: independent of each other (the trainer, the bridge, the simulator and the replay).
LAYERS: list[set[str]] = [
    {"resources", "geo", "gnss", "dialect", "intervals", "flags"},
    {"config"},
    {"model", "launch", "mavlink"},
    {"env", "actor"},
    {"learn", "bridge", "sim", "replay"},
    {"evaluation"},
    {"commands"},
    {"cli"},
]
PACKAGES = {"acr_flight": ROOT / "acr_flight", "acr_sim": ROOT / "sim"}


def _modules() -> dict[str, Path]:
    found = {}
    for package, root in PACKAGES.items():
        for path in root.rglob("*.py"):
            parts = [package, *path.relative_to(root).with_suffix("").parts]
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _part(module: str) -> str:
    """The part of the code a module belongs to: ``acr_sim`` is "sim", ``acr_flight.X...`` is "X"."""
    names = module.split(".")
    return "sim" if names[0] == "acr_sim" else names[1]


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's imports of the project's own modules (``if TYPE_CHECKING:`` blocks left out)."""

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = defaultdict(set)
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        pending: list[ast.AST] = [ast.parse(path.read_text())]
        while pending:
            node = pending.pop()
            if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
                continue
            pending.extend(ast.iter_child_nodes(node))
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [f"{base}.{a.name}" for a in node.names]
            for target in targets:
                hit = known(target)
                if hit and hit != module:
                    graph[module].add(hit)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected groups of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in list(graph):
        if v not in index:
            visit(v)
    return found


def test_every_part_of_the_code_has_a_layer():
    parts = {_part(m) for m in _modules() if "." in m and m != "acr_sim"} | {"sim"}
    assert parts - set().union(*LAYERS) == set()


def _against_the_layers(graph: dict[str, set[str]]) -> list[str]:
    """Each import of ``graph`` that points up the layers, or sideways within one."""
    rank = {part: level for level, parts in enumerate(LAYERS) for part in parts}
    wrong = []
    for module, targets in graph.items():
        a = _part(module) if "." in module else "sim"
        for target in targets:
            b = _part(target) if "." in target else "sim"
            if a == b:
                continue
            if rank[b] > rank[a]:
                wrong.append(f"{module} -> {target} (upward)")
            elif rank[b] == rank[a]:
                wrong.append(f"{module} -> {target} (sideways, both in layer {rank[a]})")
    return sorted(wrong)


def test_imports_point_down_the_layers_only():
    wrong = _against_the_layers(_imports(_modules()))
    assert not wrong, "\n".join(wrong)


def test_no_module_imports_itself_back():
    assert _cycles(_imports(_modules())) == []


def test_the_rule_sees_a_cycle_and_an_upward_import():
    """The checks themselves, on a made-up graph: they can fail."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    made_up = {"acr_flight.model.world": {"acr_flight.learn.policy", "acr_flight.config"},
               "acr_flight.bridge.mission": {"acr_sim.simulator", "acr_flight.model"}}  # fmt: skip
    assert _against_the_layers(made_up) == [
        "acr_flight.bridge.mission -> acr_sim.simulator (sideways, both in layer 4)",
        "acr_flight.model.world -> acr_flight.learn.policy (upward)",
    ]
    graph = _imports(_modules())
    assert "acr_flight.model" in graph["acr_flight.actor"]  # the walk finds real imports
