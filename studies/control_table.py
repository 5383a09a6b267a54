"""Write the controller's state, transition and fault-reaction tables into docs/control.md.

The tables are printed from the code (``cdpr_ws.control.fsm.docs_block``) between the
``<!-- fsm-table -->`` markers; tests/test_control_structure.py checks that they agree.
Usage::

    python3 studies/control_table.py [--docs docs/control.md] [--check]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from cdpr_ws.control.fsm import docs_block

START, END = "<!-- fsm-table -->", "<!-- /fsm-table -->"


def main(argv: list[str] | None = None) -> int:
    """Replace the block; with --check, exit 1 if it differs instead."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", type=Path, default=Path(__file__).parents[1] / "docs" / "control.md")
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    text = args.docs.read_text()
    if START not in text or END not in text:
        print(f"{args.docs}: no {START} ... {END} markers", file=sys.stderr)
        return 2
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    new = f"{head}{START}\n{docs_block()}\n{END}{tail}"
    if args.check:
        return 0 if new == text else 1
    fd, tmp = tempfile.mkstemp(dir=args.docs.parent, suffix=".md")
    with os.fdopen(fd, "w") as fh:
        fh.write(new)
    os.replace(tmp, args.docs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
