"""The install: core dependencies without the extras, the messages that name a missing
extra, the cdpr_ws_viz package beside the imported cdpr_ws, and the package list."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cdpr_ws import cli, plotting
from cdpr_ws.cli import main
from cdpr_ws.extras import EXTRA_OF, MissingExtraError

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
DATA = Path(__file__).parent / "data" / "calibration_craft.csv"
OPTIONAL = ("matplotlib", "PIL", "viser", "plotly", "optuna", "SALib", "dask")


def _python(code: str, *, cwd: Path | None = None, env: dict | None = None):
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=env,
    )


def _block(monkeypatch, top: str) -> None:
    """Make ``import top`` (and its submodules) fail as if it were not installed."""
    for name in list(sys.modules):
        if name == top or name.startswith(top + "."):
            monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, top, None)


# ------------------------------------------------------------------- dependencies
def _names(reqs: list[str]) -> set[str]:
    return {re.split(r"[<>=!~;\[ ]", r, maxsplit=1)[0].lower() for r in reqs}


def test_core_install_has_no_plotting_or_viewer_dependency():
    core = _names(PYPROJECT["project"]["dependencies"])
    assert {"numpy", "scipy", "casadi", "cvxpy", "clarabel"} <= core
    assert not core & {"matplotlib", "pillow", "viser", "plotly", "dask", "distributed"}
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {"matplotlib", "pillow"} <= _names(extras["plot"])
    assert {"viser", "plotly"} <= _names(extras["viewer"])
    # the test extra installs everything
    assert "cdpr-ws[plot,viewer]" in extras["test"]
    assert {"pytest", "hypothesis", "mpmath", "playwright", "ruff"} <= _names(extras["test"])
    # every optional module the code guards is in the extra that its message names
    pip_name = {"matplotlib": "matplotlib", "PIL": "pillow", "viser": "viser", "plotly": "plotly"}
    pip_name |= {"distributed": "dask", "dask": "dask"}
    pip_name |= {"optuna": "optuna", "cmaes": "cmaes", "SALib": "salib", "torch": "torch"}
    assert not core & {"optuna", "cmaes", "salib", "torch", "mkdocs"}
    assert "cdpr-ws[design]" in extras["test"] and "cdpr-ws[docs]" in extras["test"]
    assert "cdpr-ws[design]" in extras["gp"]  # gp = design + torch, not in the test extra
    assert "cdpr-ws[cluster]" in extras["test"]
    assert "dask[distributed]" in "".join(extras["cluster"])
    for module, extra in EXTRA_OF.items():
        assert pip_name[module] in _names(extras[extra]), (module, extra)


def test_ruff_is_pinned_to_the_installed_version():
    (pin,) = [r for r in PYPROJECT["project"]["optional-dependencies"]["test"] if "ruff" in r]
    m = re.fullmatch(r"ruff==([0-9.]+)", pin)
    assert m, f"ruff must be pinned exactly in the test extra, got {pin!r}"
    assert importlib.metadata.version("ruff") == m.group(1)


def test_every_package_folder_is_installed():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    want = set()
    for top, name in (("cdpr_ws", "cdpr_ws"), ("viz", "cdpr_ws_viz")):
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top).parts
            if "__pycache__" not in rel and "examples" not in rel:
                want.add(".".join((name, *rel)))
    assert want - listed == set(), "add these to [tool.setuptools] packages"


@pytest.mark.parametrize("blocked", [False, True], ids=["installed", "missing"])
def test_workspace_command_needs_no_plotting_or_viewer_module(tmp_path, blocked):
    """The README's main command runs on the core install and imports no extra's module
    (trimesh may import Pillow on its own when it is there: it is optional for it)."""
    block = "".join(f"sys.modules[{m!r}] = None\n" for m in OPTIONAL) if blocked else ""
    code = (
        f"import sys, json\n{block}"
        "from cdpr_ws.cli import main\n"
        f"rc = main(['workspace', '--step', '0.25', '--out', {str(tmp_path / 'ws')!r}])\n"
        "print(json.dumps([rc, sorted(m for m in sys.modules if sys.modules[m] is not None\n"
        f"    and m.split('.')[0] in {OPTIONAL[:1] + OPTIONAL[2:]!r})]))\n"
    )
    proc = _python(code)
    assert proc.returncode == 0, proc.stderr
    rc, loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rc == 0
    assert loaded == []
    assert (tmp_path / "ws" / "workspace.npz").is_file()


# --------------------------------------------------------- a missing extra, named
@pytest.mark.parametrize(
    "argv",
    [
        ["threshold", "--plot", "{tmp}/t.png"],
        ["calibrate", str(DATA), "--plot", "{tmp}/c.png"],
        ["release", "--pose", "2.5", "3", "0.5", "0", "0", "0", "--cable", "1", "--plot", "{tmp}"],
        ["simulate", "release", "--contact", "mid", "--out", "{tmp}", "--plot"],
    ],
    ids=lambda a: a[0],
)
def test_plot_options_without_matplotlib_name_the_plot_extra(capsys, monkeypatch, tmp_path, argv):
    _block(monkeypatch, "matplotlib")
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "install cdpr-ws[plot]" in err and "matplotlib" in err


def test_plotting_without_matplotlib_raises_missing_extra(monkeypatch):
    _block(monkeypatch, "matplotlib")
    with pytest.raises(MissingExtraError, match=r"install cdpr-ws\[plot\]") as info:
        plotting.plot_polygon(object())
    assert info.value.module == "matplotlib" and info.value.extra == "plot"


@pytest.mark.parametrize("module", ["viser", "plotly", "matplotlib"])
def test_view_without_the_viewer_extra_is_one_line_exit_2(module):
    code = (
        "import sys\n"
        f"sys.modules[{module!r}] = None\n"
        "from cdpr_ws.cli import main\n"
        "sys.exit(main(['view', '--port', '0']))\n"
    )
    proc = _python(code)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("cdpr-ws view: error:")
    assert "install cdpr-ws[viewer]" in lines[0] and module in lines[0]


def test_an_unrelated_import_error_is_not_blamed_on_an_extra(capsys, monkeypatch):
    def broken(args):
        raise ModuleNotFoundError("No module named 'nonexistent_pkg'", name="nonexistent_pkg")

    parser = cli.build_parser()
    args = parser.parse_args(["info"])
    monkeypatch.setattr(args, "_run", broken)
    monkeypatch.setattr(cli, "build_parser", lambda: _FixedParser(args))
    with pytest.raises(ModuleNotFoundError, match="nonexistent_pkg"):
        main(["info"])


class _FixedParser:
    def __init__(self, args) -> None:
        self.args = args

    def parse_args(self, argv):
        return self.args


# ------------------------------------------------------- subcommand import errors
def test_a_subcommand_module_that_fails_to_import_is_an_error_naming_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "cdpr_ws.cli.view", None)  # as if view.py were missing
    with pytest.raises(ImportError, match=r"cdpr_ws\.cli\.view"):
        cli.build_parser()


def test_a_subcommand_module_that_raises_is_an_error_naming_it(monkeypatch, tmp_path):
    (tmp_path / "broken_cmd.py").write_text("raise RuntimeError('half-written module')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "__path__", [*cli.__path__, str(tmp_path)], raising=False)
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, "broken_cmd"))
    with pytest.raises(ImportError, match=r"cdpr_ws\.cli\.broken_cmd.*half-written module"):
        cli.build_parser()


# ---------------------------------------------------------------- cdpr_ws_viz
def _clone(dest: Path) -> Path:
    ignore = shutil.ignore_patterns("__pycache__", "*.so", "*.c")
    for top in ("cdpr_ws", "viz"):
        shutil.copytree(ROOT / top, dest / top, ignore=ignore)
    return dest


_WHERE = (
    "import json, cdpr_ws, cdpr_ws_viz, cdpr_ws_viz.app, cdpr_ws_viz.panels.pose\n"
    "print(json.dumps([m.__file__ for m in "
    "(cdpr_ws, cdpr_ws_viz, cdpr_ws_viz.app, cdpr_ws_viz.panels.pose)]))\n"
)


def _where(tmp_path: Path, **kw) -> list[Path]:
    proc = _python(_WHERE, **kw)
    assert proc.returncode == 0, proc.stderr
    return [Path(p).resolve() for p in json.loads(proc.stdout.strip().splitlines()[-1])]


def test_viz_comes_from_the_tree_of_the_imported_cdpr_ws(tmp_path):
    clone = _clone(tmp_path / "clone").resolve()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(clone)}
    files = _where(tmp_path, cwd=elsewhere, env=env)
    for f in files:
        assert clone in f.parents, files
    # run from the clone's root (sys.path[0] is the current folder)
    proc = subprocess.run(
        [sys.executable, "-c", _WHERE],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=clone,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    assert proc.returncode == 0, proc.stderr
    for f in json.loads(proc.stdout.strip().splitlines()[-1]):
        assert clone in Path(f).resolve().parents, f


def test_viz_of_the_installed_tree_is_unchanged(tmp_path):
    files = _where(tmp_path, cwd=tmp_path)
    core = files[0].parent.parent
    for f in files:
        assert core in f.parents, files
