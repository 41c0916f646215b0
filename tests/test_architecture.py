"""The layering rules of docs/ARCHITECTURE.md, checked on the source: no import cycle inside the
package, no module importing another's private names, and inference (policies, evaluation,
the robot link) never importing training code.

Imports are read from the syntax tree, function-level ones included (they run too); imports
under `if TYPE_CHECKING:` are left out (they never run)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = {"tests", "bench", "studies", "build", "docs", ".venv", ".ci", ".git"}

#: Training code: the training loops' package.
TRAINING = "legnav.learning.train"
#: What runs a trained model: none of it may reach training code.
INFERENCE_ROOTS = (
    "legnav.learning.policy",
    "legnav.learning.models.mpc",
    "legnav.learning.evaluation.evaluate",
    "legnav.learning.nav.map_policy",
)
#: Modules whose import must not import torch: the policy seam and what the robot link needs of it.
TORCH_FREE = ("legnav.learning.policy", "legnav.learning.decision", "legnav.robot_link.autonomy")


def _modules() -> dict[str, Path]:
    out = {}
    for f in ROOT.rglob("*.py"):
        rel = f.relative_to(ROOT)
        if rel.parts[0] in SKIP or any(p.startswith(".") for p in rel.parts):
            continue
        parts = ("legnav",) + rel.with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _runtime_imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        for node in _runtime_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = package[: len(package) - node.level + 1] if node.level else []
                where = ".".join(base + (node.module.split(".") if node.module else []))
                subs = [f"{where}.{a.name}" for a in node.names if f"{where}.{a.name}" in mods]
                targets = subs + ([where] if len(subs) < len(node.names) else [])
            graph[name] |= {t for t in targets if t in mods and t != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected parts with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                part = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    part.append(w)
                    if w == v:
                        break
                if len(part) > 1:
                    out.append(sorted(part))
    return out


def test_no_import_cycle_inside_the_package():
    graph = import_graph()
    assert len(graph) > 100  # the whole package was read
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_a_private_name_of_another():
    mods = _modules()
    found = []
    for name, path in mods.items():
        for node in _runtime_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                found += [
                    f"{name}: {a.name}" for a in node.names if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert found == []


def test_inference_imports_no_training_code():
    graph = import_graph()
    roots = list(INFERENCE_ROOTS) + [m for m in graph if m.startswith("legnav.robot_link.")]
    seen: set[str] = set()
    todo = [r for r in roots if r in graph]
    assert len(todo) == len(roots)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph[m])
    training = sorted(m for m in seen if m == TRAINING or m.startswith(TRAINING + "."))
    assert training == [], f"inference reaches training code: {training}"


#: The map chain's two halves: what builds a map once (MAPPING) and what runs at every step (the
#: rest of learning/nav/ but its commands, which run both).
MAPPING = "legnav.learning.nav.mapping"
MAP_CHAIN_COMMANDS = "legnav.learning.nav.commands"


def _reaches(graph: dict[str, set[str]], roots: list[str]) -> set[str]:
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph[m])
    return seen


def test_the_map_chain_at_run_time_imports_none_of_its_build():
    graph = import_graph()
    run = [
        m
        for m in graph
        if m.startswith("legnav.learning.nav.")
        and not (m == MAPPING or m.startswith(MAPPING + "."))
        and m != MAP_CHAIN_COMMANDS
    ]
    assert "legnav.learning.nav.map_policy" in run and len(run) >= 6
    build = sorted(m for m in _reaches(graph, run) if m == MAPPING or m.startswith(MAPPING + "."))
    assert build == [], f"the map chain's run-time modules reach its build modules: {build}"


def test_the_run_time_check_sees_a_build_import():
    graph = {"legnav.learning.nav.map_policy": {"legnav.learning.nav.mapping.map_build"}}
    graph["legnav.learning.nav.mapping.map_build"] = set()
    assert "legnav.learning.nav.mapping.map_build" in _reaches(graph, ["legnav.learning.nav.map_policy"])


#: What each folder may import (docs/ARCHITECTURE.md, "What each folder may import"): a folder
#: imports the base modules and the folders listed, nothing above them.
BASE = {"legnav", "legnav.errors", "legnav.flags", "legnav.outputs", "legnav.lazy"}
MAY_IMPORT = {
    "schemas": set(),
    "log": {"schemas"},
    "recorder": {"schemas", "log", "replay"},
    "convert": {"schemas", "log"},
    "replay": {"schemas", "log", "convert"},
    "sim": {"schemas", "log"},
    "learning": {"schemas", "log", "replay", "sim"},
    "robot_link": {"schemas", "log", "replay", "sim", "learning"},
    "pipelines": {"schemas", "log", "replay", "sim", "learning"},
}


def _folder(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in MAY_IMPORT) else ""


def test_each_folder_imports_only_the_layers_below_it():
    graph = import_graph()
    found = []
    for m, targets in graph.items():
        f = _folder(m)
        if f not in MAY_IMPORT:
            continue
        for t in targets:
            tf = _folder(t)
            if t in BASE or tf == f or tf == "":
                continue
            if tf not in MAY_IMPORT[f]:
                found.append(f"{m} -> {t}")
    assert found == []


def test_the_layer_check_sees_an_upward_import():
    assert _folder("legnav.log.reader") == "log" and "learning" not in MAY_IMPORT["log"]
    assert _folder("legnav.schemas.cdr") == "schemas" and "log" not in MAY_IMPORT["schemas"]


def test_the_policy_seam_imports_no_torch():
    """A teleop-only drive and the link's fixed policy load without torch (a fresh interpreter)."""
    import subprocess
    import sys

    for module in TORCH_FREE:
        code = f"import sys, {module}; assert 'torch' not in sys.modules, 'torch imported'"
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert run.returncode == 0, f"{module}: {run.stderr.strip().splitlines()[-1:]}"


def _test_module_imports(source: str) -> list[str]:
    """The test modules (`test_*`) a file's source imports, at any depth."""
    names = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
        elif isinstance(node, ast.Import):
            names.extend(a.name for a in node.names)
    return [n for n in names if n.split(".")[-1].startswith("test_")]


def test_no_test_module_imports_another():
    """What tests share lives in tests/'s helper modules and conftest.py files, not in another test."""
    found = {
        str(p.relative_to(ROOT)): bad
        for p in sorted((ROOT / "tests").rglob("test_*.py"))
        if (bad := _test_module_imports(p.read_text()))
    }
    assert found == {}


def test_the_test_import_check_sees_one():
    assert _test_module_imports("def f():\n    from test_link import serve\n") == ["test_link"]
    assert _test_module_imports("from linkrig import serve\nimport json\n") == []
