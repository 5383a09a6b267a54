"""The import layering of cdpr_ws (docs/architecture.md), checked on the source.

Every module has a layer; a module may import only modules of lower layers, or of its
own layer when the whole graph stays acyclic. Imports sit at module top, except in the
CLI, which imports a subcommand's machinery only when that subcommand runs (so
``cdpr-ws info`` does not load CasADi's code generation, the viewer or the simulator).
A new module fails :func:`test_every_module_has_a_layer` until it is placed here and in
docs/architecture.md.
"""

from __future__ import annotations

import ast
import collections
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "cdpr_ws"

LAYERS: dict[str, int] = {
    # 0 foundation: no cdpr_ws import but errors
    "errors": 0,
    "io": 0,
    "palette": 0,
    "extras": 0,
    "rotation": 0,
    "sets": 0,
    "executor": 0,
    # 1 descriptions and the λ-space numerics (no robot in sight)
    "robot": 1,
    "caspr": 1,
    "lambda_space": 1,
    "lambda_space.decomposition": 1,
    "lambda_space.min_norm": 1,
    "lambda_space.region": 1,
    # 2 the symbolic and compiled statics
    "model": 2,
    "statics_kernel": 2,
    # 3 per-pose physics on a model
    "tension": 3,
    "tension.problem": 3,
    "tension.pinv": 3,
    "tension.qp": 3,
    "tension.polygon_method": 3,
    "tension.realtime": 3,
    "tension.rate": 3,
    "feasibility": 3,
    "polygon_kernel": 3,
    "collision": 3,
    "capacity": 3,
    "interference": 3,
    "drive": 3,
    "trajectory": 3,
    # 4 robot-level analyses
    "polygon": 4,
    "workspace": 4,
    "release": 4,
    "plan_table": 4,
    "detection": 4,
    "localisation": 4,
    # 5 planning on analyses
    "retreat": 5,
    "rescue": 5,
    "refine": 5,
    "design": 5,
    "design_optimize": 5,
    "sensitivity": 5,
    "compare": 5,
    # 6 the real-time controller (never imports the simulator)
    "control": 6,
    "control.config": 6,
    "control.controller": 6,
    "control.detectors": 6,
    "control.fsm": 6,
    "control.isolation": 6,
    "control.law": 6,
    "control.monitor": 6,
    "control.period": 6,
    "control.plans": 6,
    "control.reference": 6,
    "control.release": 6,
    "control.restart": 6,
    "control.restored": 6,
    "control.status": 6,
    "control.stop": 6,
    "control.stoplaw": 6,
    "control.watchdog": 6,
    "control.windin": 6,
    # 7 the plant and the closed loop
    "sim": 7,
    # 8 experiments and campaigns
    "experiments": 8,
    # 9 presentation
    "plotting": 9,
    "design_report": 9,
    # 10 entry points
    "": 10,
    "__main__": 10,
    "cli": 10,
    "cli.__main__": 10,
    "cli.common": 10,
    "cli.calibrate": 10,
    "cli.info": 10,
    "cli.release": 10,
    "cli.simulate": 10,
    "cli.tensions": 10,
    "cli.threshold": 10,
    "cli.view": 10,
    "cli.workspace": 10,
    "cli.design": 10,
    "cli.importer": 10,
    "cli.compare": 10,
}

LAZY_ALLOWED = ("cli",)
"""Modules (and their submodules) allowed to import cdpr_ws modules inside functions."""


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _targets(mod: str, node: ast.AST, mods: dict[str, Path]) -> list[str]:
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names if a.name.split(".")[0] == "cdpr_ws"]
        return [n.removeprefix("cdpr_ws").lstrip(".") for n in names]
    assert isinstance(node, ast.ImportFrom)
    if node.level == 0:
        if not (node.module or "").startswith("cdpr_ws"):
            return []
        base = node.module.removeprefix("cdpr_ws").lstrip(".")
    else:
        pkg = mod.split(".") if mods[mod].name == "__init__.py" else mod.split(".")[:-1]
        pkg = [p for p in pkg if p]
        pkg = pkg[: len(pkg) - (node.level - 1)]
        base = ".".join(pkg + ([node.module] if node.module else []))
    out = []
    for alias in node.names:
        full = f"{base}.{alias.name}".lstrip(".")
        out.append(full if full in mods else base)
    return out


def import_graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(module-level imports, imports inside functions) between cdpr_ws modules;
    imports under ``if TYPE_CHECKING:`` are left out (they never run)."""
    mods = _modules()
    top: dict[str, set[str]] = collections.defaultdict(set)
    inner: dict[str, set[str]] = collections.defaultdict(set)
    for mod, path in mods.items():
        stack: list[tuple[ast.AST, tuple[ast.AST, ...]]] = [(ast.parse(path.read_text()), ())]
        while stack:
            node, parents = stack.pop()
            for child in ast.iter_child_nodes(node):
                stack.append((child, (*parents, node)))
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            if any(
                isinstance(p, ast.If) and "TYPE_CHECKING" in ast.unparse(p.test) for p in parents
            ):
                continue
            in_function = any(
                isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef)) for p in parents
            )
            for target in _targets(mod, node, mods):
                while target and target not in mods:
                    target = target.rpartition(".")[0]
                if target != mod and target in mods:
                    (inner if in_function else top)[mod].add(target)
    return top, inner


def test_every_module_has_a_layer() -> None:
    missing = sorted(set(_modules()) - set(LAYERS))
    assert not missing, f"place these modules in LAYERS and docs/architecture.md: {missing}"
    stale = sorted(set(LAYERS) - set(_modules()))
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_imports_go_down_the_layers() -> None:
    top, inner = import_graph()
    wrong = [
        f"{src or 'cdpr_ws'} (layer {LAYERS[src]}) imports {dst} (layer {LAYERS[dst]})"
        for edges in (top, inner)
        for src, dsts in edges.items()
        for dst in dsts
        if LAYERS[dst] > LAYERS[src]
    ]
    assert not wrong, "\n".join(wrong)


def test_the_import_graph_has_no_cycle() -> None:
    top, inner = import_graph()
    edges = {m: top[m] | inner[m] for m in _modules()}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                cycle = [*path[path.index(n) :], n]
                raise AssertionError("import cycle: " + " -> ".join(x or "cdpr_ws" for x in cycle))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)


def test_imports_sit_at_module_top_outside_the_cli() -> None:
    _, inner = import_graph()
    hidden = {
        src: sorted(dsts)
        for src, dsts in inner.items()
        if dsts and not any(src == p or src.startswith(p + ".") for p in LAZY_ALLOWED)
    }
    assert not hidden, f"move these imports to module top (or document why not): {hidden}"


def test_the_checker_sees_a_cycle_and_a_layer_violation(tmp_path, monkeypatch) -> None:
    """The checks above can fail: a fake package where robot imports control."""
    pkg = tmp_path / "cdpr_ws"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "robot.py").write_text("from .control import X\n")
    (pkg / "control.py").write_text("def f():\n    from .robot import Y\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["ROOT"]), "ROOT", pkg)
    top, inner = import_graph()
    assert top["robot"] == {"control"} and inner["control"] == {"robot"}
    for check, words in (
        (test_the_import_graph_has_no_cycle, "control -> robot -> control"),
        (test_imports_go_down_the_layers, "robot (layer 1) imports control (layer 6)"),
        (test_imports_sit_at_module_top_outside_the_cli, "'control': ['robot']"),
    ):
        try:
            check()
        except AssertionError as err:
            assert words in str(err), str(err)
        else:  # pragma: no cover
            raise AssertionError(f"{check.__name__} did not fail on the fake package")
