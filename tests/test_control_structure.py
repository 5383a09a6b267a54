"""The controller package's structure (issue 21 §1): size limits, one transition table
that the docs print, every constant named."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from cdpr_ws.control import fsm

PACKAGE = Path(__file__).resolve().parents[1] / "cdpr_ws" / "control"
DOCS = Path(__file__).resolve().parents[1] / "docs" / "control.md"
MAX_CLASS_LINES = 400
MAX_FUNCTION_LINES = 80


def _sizes():
    """(kind, qualified name, lines) of every class and function in the package."""
    for path in sorted(PACKAGE.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                yield "class", f"{path.name}:{node.name}", node.end_lineno - node.lineno + 1
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield "function", f"{path.name}:{node.name}", node.end_lineno - node.lineno + 1


def test_no_class_over_400_lines_and_no_function_over_80():
    sizes = list(_sizes())
    assert len(sizes) > 50  # the walk found the package
    too_big = [
        (kind, name, n)
        for kind, name, n in sizes
        if n > (MAX_CLASS_LINES if kind == "class" else MAX_FUNCTION_LINES)
    ]
    assert not too_big, too_big


def test_the_size_check_would_catch_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES + 1))
    tree = ast.parse(f"def f():\n{body}\n")
    node = tree.body[0]
    assert node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES


def _docs_block() -> str:
    text = DOCS.read_text()
    start, end = "<!-- fsm-table -->", "<!-- /fsm-table -->"
    assert start in text and end in text, "docs/control.md lacks the fsm-table markers"
    return text.split(start, 1)[1].split(end, 1)[0].strip()


def test_the_docs_print_the_transition_table_from_the_code():
    """docs/control.md#states holds exactly the tables of fsm.docs_block() (regenerate:
    ``python -m cdpr_ws.control.fsm``)."""
    assert _docs_block() == fsm.docs_block().strip()


def test_the_docs_table_parses_back_to_the_code_table():
    """The docs' transition rows, parsed, are the code's TABLE (every row, no other)."""
    rows = {}
    for line in _docs_block().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`") and cells[1].startswith("`"):
            if cells[2].startswith("`"):
                rows[(cells[0].strip("`"), cells[1].strip("`"))] = (
                    cells[2].strip("`"),
                    cells[3],
                )
    assert rows == fsm.TABLE


def test_the_table_is_closed():
    """Every state and event of the table is declared, every state but ``start`` is
    reached, and every state but ``braked`` has a way to ``braked`` (a fault in any
    state is answered)."""
    states = set(fsm.STATES)
    assert {s for s, _ in fsm.TABLE} <= states
    assert {n for n, _ in fsm.TABLE.values()} <= states
    assert {e for _, e in fsm.TABLE} == set(fsm.EVENTS)
    reached = {n for n, _ in fsm.TABLE.values()}
    assert states - reached == {"start"}
    for s in states - {"braked"}:
        assert fsm.TABLE[(s, "stop0")][0] == "braked", s
    for cat, _, _ in fsm.FAULT_REACTIONS.values():
        assert cat in (0, 1, 2)


@pytest.mark.parametrize("module", sorted(p.name for p in PACKAGE.glob("*.py")))
def test_every_module_constant_has_a_docstring(module):
    """A module-level UPPER_CASE number has a docstring (its unit and reason)."""
    tree = ast.parse((PACKAGE / module).read_text())
    body = tree.body
    for i, node in enumerate(body):
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
            if isinstance(target, ast.Name) and target.id.isupper():
                if isinstance(node.value, ast.Constant) and isinstance(
                    node.value.value, (int, float)
                ):
                    nxt = body[i + 1] if i + 1 < len(body) else None
                    assert (
                        isinstance(nxt, ast.Expr)
                        and isinstance(nxt.value, ast.Constant)
                        and isinstance(nxt.value.value, str)
                    ), f"{module}: {target.id} has no docstring"
