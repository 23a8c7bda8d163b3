"""The package's import graph obeys the layering rule of DEVELOPERS.md and has no cycle.

Layers, bottom to top; a module may import its own subpackage and any lower layer, never a
higher one or a sibling of its own layer. Every import counts, deferred (inside a function)
and TYPE_CHECKING ones included.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "intentnav"
LAYERS = (
    ("__init__", "errors"),
    ("checks", "io", "labels", "layout", "metrics", "process"),
    ("geometry",),
    ("data",),
    ("model", "scene", "sim"),
    ("fusion",),
    ("estimator",),
    ("evaluation", "online", "viz"),
    ("benchmarks", "replay", "report"),
    ("reproduce",),
    ("cli",),
    ("__main__",),
)
RANK = {part: i for i, parts in enumerate(LAYERS) for part in parts}


def _modules() -> dict[str, Path]:
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        mods["intentnav." + ".".join(parts)] = path
    return mods


def _imports(path: Path, module: str) -> set[str]:
    out = set()
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "intentnav"}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            if base.split(".")[0] == "intentnav":
                out.add(base)
                out |= {f"{base}.{a.name}" for a in node.names}
    return out


def _top(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: {i for i in _imports(p, m) if i in mods and i != m} for m, p in mods.items()}


def test_every_module_has_a_layer():
    missing = sorted({_top(m) for m in _modules()} - set(RANK))
    assert not missing, f"add these to LAYERS (and DEVELOPERS.md): {missing}"


def test_no_import_runs_upward_or_sideways():
    bad = []
    for mod, deps in _graph().items():
        for dep in deps:
            a, b = _top(mod), _top(dep)
            if a != b and RANK[b] >= RANK[a]:
                bad.append(f"{mod} imports {dep} ({a}: layer {RANK[a]}, {b}: layer {RANK[b]})")
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycle():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                return stack[stack.index(d) :] + [d]
            if d not in state and (cycle := visit(d)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m)):
            raise AssertionError("import cycle: " + " -> ".join(cycle))


def test_the_checker_sees_violations(tmp_path):
    """The rule catches what it should: an upward import and a deferred one."""
    path = tmp_path / "x.py"
    path.write_text("from intentnav.cli import main\ndef f():\n    from intentnav.reproduce import Pipeline\n")
    assert _imports(path, "intentnav.data.x") >= {"intentnav.cli", "intentnav.reproduce"}


# Names of one module's outputs that another reads back: only ``layout`` spells them, so that a
# dependency through a file name is an import the tests above can see.
OUTPUT_NAMES = (
    r"trav_\{",
    r"free_\{",
    r'"segment\.json"',
    r"\.chunk_\{",
    r"segment_\{",
    r'"segment_builtin"',
    r'"dataset" / "cache"',
    r'/ "train" /',
    r'f"seed\{',
    r'"stage\.json"',
    r'"results\.json"',
    r'"ablation\.json"',
    r'"cases\.npz"',
)


def test_only_layout_spells_the_shared_output_names():
    import re

    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.name == "layout.py" and path.parent == PACKAGE:
            continue
        text = path.read_text()
        for pattern in OUTPUT_NAMES:
            for m in re.finditer(pattern, text):
                line = text[: m.start()].count("\n") + 1
                found.append(f"{path.relative_to(PACKAGE)}:{line}: {m.group(0)}")
    assert not found, found
