"""Helpers shared by the subcommands: robot option, JSON output, float parsing."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from ..errors import InputError


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """``--robot NAME|PATH`` (default: the embedded ``craft``)."""
    parser.add_argument(
        "--robot",
        default="craft",
        metavar="NAME|PATH",
        help="embedded robot name or robot TOML file (default: craft)",
    )


def add_pose_argument(parser: argparse.ArgumentParser) -> None:
    """``--pose X Y Z ROLL PITCH YAW`` (required); parse it with :func:`parse_pose`."""
    parser.add_argument(
        "--pose",
        nargs="+",
        required=True,
        metavar="V",
        help="X Y Z ROLL PITCH YAW [m, m, m, rad, rad, rad]",
    )


def parse_pose(values: list[str]) -> list[float]:
    """The six numbers of ``--pose``, with an error naming the option and the bad value."""
    return parse_floats(values, "--pose", 6)


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    """``--json``: print one JSON object instead of tables."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def parse_floats(values: list[str], name: str, count: int | None = None) -> list[float]:
    """Parse CLI numbers, with an error naming the option and the bad value."""
    if count is not None and len(values) != count:
        raise InputError(f"{name} takes {count} numbers, got {len(values)}: {' '.join(values)}")
    out = []
    for v in values:
        try:
            f = float(v)
        except ValueError as err:
            raise InputError(f"{name}: not a number: {v!r}") from err
        if not math.isfinite(f):
            raise InputError(f"{name}: not a finite number: {v!r}")
        out.append(f)
    return out


def _clean(obj: Any) -> Any:
    """Make numpy scalars/arrays and non-finite floats JSON-safe (NaN/inf -> null)."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (NaN and inf become null)."""
    json.dump(_clean(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def to_jsonable(obj: Any) -> Any:
    """The JSON-safe version of obj (see print_json)."""
    return _clean(obj)
