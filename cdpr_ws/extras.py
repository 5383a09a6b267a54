"""Optional dependencies: which ``pip install 'cdpr-ws[EXTRA]'`` extra provides a module.

The core install carries only what the computation needs. Plotting (matplotlib,
Pillow) is the ``plot`` extra, the browser viewer (viser, plotly) the ``viewer``
extra, Dask distributed (``--scheduler``) the ``cluster`` extra, Optuna, CMA-ES and
SALib (``cdpr-ws design optimize``, Sobol indices) the ``design`` extra, torch (Optuna's
Gaussian-process sampler) the ``gp`` extra. Their modules are
imported inside the functions that use them, never at import time, so ``import
cdpr_ws`` and the non-plotting commands work without them; :func:`require` turns a
missing one into a :class:`MissingExtraError` that says which
extra to install.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import CdprError

__all__ = ["EXTRA_OF", "MissingExtraError", "extra_for", "require"]

EXTRA_OF: dict[str, str] = {
    "matplotlib": "plot",
    "PIL": "plot",
    "viser": "viewer",
    "plotly": "viewer",
    "distributed": "cluster",
    "dask": "cluster",
    "optuna": "design",
    "cmaes": "design",
    "SALib": "design",
    "torch": "gp",
}
"""Top-level import name -> the extra of ``cdpr-ws`` that installs it."""


class MissingExtraError(CdprError):
    """An optional dependency is not installed; the message names the extra to install.

    Attributes:
        module: the top-level module that could not be imported (``matplotlib``).
        extra: the extra that provides it (``plot``).
    """

    def __init__(self, module: str, extra: str, purpose: str) -> None:
        self.module = module
        self.extra = extra
        super().__init__(
            f"{purpose} needs {module}, which is not installed; "
            f"install cdpr-ws[{extra}] (pip install 'cdpr-ws[{extra}]')"
        )


def extra_for(err: ImportError) -> MissingExtraError | None:
    """The :class:`MissingExtraError` for an ImportError of an optional module, or None
    when the missing module is not one of an extra's (then it is a real bug)."""
    name = (getattr(err, "name", None) or "").split(".")[0]
    extra = EXTRA_OF.get(name)
    if extra is None:
        return None
    return MissingExtraError(name, extra, "this command")


def require(module: str, purpose: str, extra: str | None = None) -> ModuleType:
    """Import the optional ``module`` (its top level a key of :data:`EXTRA_OF`) and
    return it; ``purpose`` is what needs it (for the message), ``extra`` the extra to
    name when it is not the module's own (the viewer also needs matplotlib).

    Raises:
        MissingExtraError: it is not installed; the message names the extra.
    """
    extra = extra or EXTRA_OF[module.split(".")[0]]
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingExtraError(module.split(".")[0], extra, purpose) from err
