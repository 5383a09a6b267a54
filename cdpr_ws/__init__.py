"""cdpr_ws: collaborative cable-driven parallel robots.

Workspaces, tension distribution, cable-human collision thresholds and detection,
safe cable release, a real-time controller and its closed-loop simulator.
Reference: Rousseau, Chevallereau, Caro, Mechatronics 86 (2022) 102850.
"""

from .errors import CdprError, InputError, RobotFileError, UnknownNameError
from .model import Model, get_model, rotation_matrix
from .robot import Robot, available_robots, load_robot
from .tension import TensionResult, solve_tensions

__version__ = "0.1.0"
"""The version: the one source of the installed metadata (pyproject.toml reads it) and of
``cdpr-ws --version``; CHANGELOG.md has a section for it."""

__all__ = [
    "CdprError",
    "InputError",
    "Model",
    "Robot",
    "RobotFileError",
    "TensionResult",
    "UnknownNameError",
    "__version__",
    "available_robots",
    "get_model",
    "load_robot",
    "rotation_matrix",
    "solve_tensions",
]
