"""Print the import graph of cdpr_ws by layer, as the Markdown table of docs/architecture.md.

    python3 studies/import_graph.py > /tmp/graph.md

The layers and the checks live in tests/test_architecture.py; this script only prints
them, so the table in the docs is regenerated, never edited.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.test_architecture import LAYERS, import_graph


def main() -> None:
    top, inner = import_graph()
    print("| layer | module | imports (cdpr_ws modules) |")
    print("|---|---|---|")
    for mod in sorted(LAYERS, key=lambda m: (LAYERS[m], m)):
        name = f"cdpr_ws.{mod}" if mod else "cdpr_ws"
        deps = sorted(top[mod])
        lazy = sorted(inner[mod] - top[mod])
        text = ", ".join(d or "cdpr_ws" for d in deps) or "—"
        if lazy:
            text += " (when run: " + ", ".join(lazy) + ")"
        print(f"| {LAYERS[mod]} | `{name}` | {text} |")


if __name__ == "__main__":
    main()
