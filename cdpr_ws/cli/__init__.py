"""The ``cdpr-ws`` command.

Each subcommand lives in its own module of this package and defines:

    NAME: str                       the subcommand name
    HELP: str                       one line for ``cdpr-ws --help``
    def add_arguments(parser)       argparse set-up (import nothing heavy here)
    def run(args) -> int            the work; returns the exit code

and is listed in ``COMMANDS`` below. A :class:`~cdpr_ws.errors.CdprError` raised by
``run`` becomes one line on stderr and exit code 2, with no traceback; so does an
argparse usage error. Ctrl-C exits with code 130 and a one-line message. A missing
optional dependency (matplotlib for ``--plot``, viser for ``view``) is one line that
names the extra to install, exit code 2. A subcommand module that fails to import is
an error naming that module (never a silently missing subcommand). A warning is one
line, ``cdpr-ws CMD: warning: ...``, without a source path or code line.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import warnings
from collections.abc import Sequence

from ..errors import CdprError, CdprWarning
from ..extras import extra_for

# module names (in this package) of the subcommands, in --help order
COMMANDS = (
    "info",
    "tensions",
    "workspace",
    "compare",
    "threshold",
    "calibrate",
    "release",
    "simulate",
    "view",
    "design",
    "importer",
)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # argparse takes "-1e-3" for an option (its pattern knows no exponents); values
        # such as --pose ... -1e-3 must stay numbers
        self._negative_number_matcher = re.compile(
            r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-inf$|^-nan$"
        )

    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own code)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of every available subcommand."""
    from .. import __version__

    parser = _Parser(
        prog="cdpr-ws",
        description="Collaborative cable-driven parallel "
        "robots: workspaces, tensions, collisions, release, control.",
    )
    parser.add_argument("--version", action="version", version=f"cdpr-ws {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        modname = f"{__name__}.{name}"
        try:
            mod = importlib.import_module(modname)
        except Exception as err:
            raise ImportError(
                f"cdpr-ws: the subcommand module {modname} failed to import "
                f"({type(err).__name__}: {err})",
                name=modname,
            ) from err
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cdpr-ws`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    previous = warnings.showwarning
    warnings.showwarning = _one_line_warning(args.command)
    try:
        return int(args._run(args) or 0)
    except CdprError as err:
        print(f"cdpr-ws {args.command}: error: {err}", file=sys.stderr)
        return 2
    except ImportError as err:
        missing = extra_for(err)
        if missing is None:
            raise
        print(f"cdpr-ws {args.command}: error: {missing}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cdpr-ws {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    finally:
        warnings.showwarning = previous


def _one_line_warning(command: str):
    """A ``warnings.showwarning`` that prints one line, ``cdpr-ws CMD: warning: ...``,
    without the source file and line the default shows (a user's warning is about their
    input, not about the code)."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        kind = "" if issubclass(category, CdprWarning) else f" ({category.__name__})"
        print(f"cdpr-ws {command}: warning{kind}: {text}", file=file or sys.stderr)

    return show


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
