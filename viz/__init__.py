"""cdpr_ws_viz: the viser browser viewer of cdpr_ws (installed from the viz/ folder).

The folder is ``viz/`` but the import name is ``cdpr_ws_viz`` (pyproject.toml maps one
to the other), so Python cannot find it on ``sys.path`` the way it finds ``cdpr_ws/``.
With a clone on ``PYTHONPATH`` (or run from a clone's root), ``cdpr_ws`` would come
from the clone and ``cdpr_ws_viz`` from the installed tree. So this package follows
the ``cdpr_ws`` actually imported: when a ``viz/`` folder stands beside it and is not
this one, that folder becomes the package (its ``__init__`` runs in place of this one
and every submodule is imported from it). See docs/viewer.md.
"""

from __future__ import annotations

import os

import cdpr_ws as _core


def _sibling_viz() -> str | None:
    """The ``viz/`` folder beside the imported ``cdpr_ws`` when it is another tree's."""
    here = os.path.dirname(os.path.realpath(__file__))
    root = os.path.dirname(os.path.dirname(os.path.realpath(_core.__file__)))
    there = os.path.join(root, "viz")
    if there != here and os.path.isfile(os.path.join(there, "__init__.py")):
        return there
    return None


_there = _sibling_viz()
if _there is not None:
    __file__ = os.path.join(_there, "__init__.py")
    __path__ = [_there]
    if __spec__ is not None:
        __spec__.origin = __file__
        __spec__.submodule_search_locations = [_there]
    with open(__file__, encoding="utf-8") as _f:
        exec(compile(_f.read(), __file__, "exec"))  # the other tree's __init__, here
