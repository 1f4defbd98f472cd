"""The package graph is a straight line: no import cycle, no stage importing a later one.

Imports are read with ``ast`` from the source (top-level and function-level alike, so a deferred import
cannot hide a tie), without importing anything.  The order is the README's architecture section:

    base (errors, frames, numfmt, signal, _progress, _blas, _shipped) -> io -> model -> kinematics -> grf -> dynamics
        -> reconstruct (the dynamically consistent solve) -> gait (events, cycles, spatio-temporal) -> pipeline -> batch

and none of these imports the layers built on them (baseline, synthetic, cli).
"""

from __future__ import annotations

import ast
from pathlib import Path

import gaitopt

ROOT = Path(gaitopt.__file__).parent
BASE = ("errors", "frames", "numfmt", "signal", "_progress", "_blas", "_shipped", "_c3d_spawn", "_c3d_check", "_files")
STAGES = ("io", "model", "kinematics", "grf", "dynamics", "reconstruct", "gait", "pipeline", "batch")
ABOVE = ("baseline", "synthetic", "cli", "__main__")


def _modules() -> dict:
    out = {}
    for f in ROOT.rglob("*.py"):
        parts = ("gaitopt",) + f.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list:
    """(imported gaitopt module, line) for every import statement in the file."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                target = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "gaitopt":
                continue
            for a in node.names:  # "from gaitopt.model import humanoid" imports the submodule
                sub = f"{target}.{a.name}"
                out.append((sub if sub in MODULES else target, node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "gaitopt"]
    return out


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _cycles(graph: dict) -> list:
    """Strongly connected components with more than one node (Tarjan, iterative)."""
    index, low, on, stack, cycles, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter[0]
                counter[0] += 1
                stack.append(v)
                on.add(v)
            for j in range(i, len(graph[v])):
                w = graph[v][j]
                if w not in index:
                    work += [(v, j + 1), (w, 0)]
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        cycles.append(sorted(comp))
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[v])
    return cycles


def test_no_import_cycle_between_modules():
    graph = {m: sorted({t for t, _ in _imports(m, f) if t in MODULES and t != m}) for m, f in MODULES.items()}
    cycles = _cycles(graph)
    assert not cycles, f"import cycles: {cycles}"


def test_stages_import_only_earlier_stages():
    upward = []
    for m, f in MODULES.items():
        layer = _layer(m)
        if layer not in BASE + STAGES:
            continue
        for target, line in _imports(m, f):
            t = _layer(target)
            if t in ABOVE or (layer in BASE and t in STAGES) or (layer in STAGES and t in STAGES and STAGES.index(t) > STAGES.index(layer)):
                upward.append(f"{f.relative_to(ROOT.parent)}:{line} imports {target}")
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_the_checker_sees_an_upward_import_and_a_cycle(tmp_path):
    # The parser must resolve relative and submodule imports, or the two tests above prove nothing.
    p = tmp_path / "x.py"
    p.write_text("from ..grf import types\nfrom gaitopt.pipeline import run\n")
    assert [t for t, _ in _imports("gaitopt.io.x", p)] == ["gaitopt.grf.types", "gaitopt.pipeline"]
    assert _layer("gaitopt.grf.types") == "grf"
    assert _cycles({"a": ["b"], "b": ["c"], "c": ["a", "d"], "d": []}) == [["a", "b", "c"]]
    assert _cycles({"a": ["b"], "b": ["c"], "c": [], "d": ["a"]}) == []
