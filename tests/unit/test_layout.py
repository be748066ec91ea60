"""The layout's rules, read from the source: who may import whom, and no import cycle."""

from __future__ import annotations

import ast
from pathlib import Path

from ..conftest import ROOT

PACKAGES = ("abs_common", "abs_node", "plant_node", "abs_testcell")
MAY_IMPORT = {
    "abs_common": {"abs_common"},
    "abs_node": {"abs_common", "abs_node"},
    "plant_node": {"abs_common", "plant_node"},
    "abs_testcell": set(PACKAGES),
}


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports() -> dict[str, set[str]]:
    """Every project module -> the project modules it imports (anywhere in the file)."""
    out: dict[str, set[str]] = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            mod = _module(path)
            here = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
            deps = set()
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    deps |= {a.name for a in node.names}
                elif isinstance(node, ast.ImportFrom):
                    base = node.module or ""
                    if node.level:
                        base = ".".join(here[: len(here) - node.level + 1] + ([base] if base else []))
                    deps.add(base)
                    deps |= {f"{base}.{a.name}" for a in node.names}
            out[mod] = {d for d in deps if d.split(".")[0] in PACKAGES}
    return out


def test_packages_import_only_downwards():
    bad = [(m, d) for m, deps in imports().items() for d in deps if d.split(".")[0] not in MAY_IMPORT[m.split(".")[0]]]
    assert not bad, bad


def test_no_import_cycle():
    graph = imports()
    mods = set(graph)
    edges = {m: {d for d in deps if d in mods and d != m and not m.startswith(d + ".")} for m, deps in graph.items()}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, stack: list[str]) -> bool:
        state[m] = 1
        for d in sorted(edges[m]):
            if state.get(d) == 1:
                cycle.extend(stack[stack.index(d):] + [d] if d in stack else [m, d])
                return True
            if d not in state and visit(d, stack + [d]):
                return True
        state[m] = 2
        return False

    for m in sorted(mods):
        if m not in state and visit(m, [m]):
            break
    assert not cycle, " -> ".join(cycle)


def test_no_sys_path_insert_anywhere():
    hits = [str(p.relative_to(ROOT)) for d in (*PACKAGES, "tests", "bench", "scripts")
            for p in (ROOT / d).rglob("*.py") if "sys.path.insert" in p.read_text(encoding="utf-8") and p.name != "test_layout.py"]
    assert not hits, hits
