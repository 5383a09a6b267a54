"""Frame optimisation on Optuna: one or several objectives over a design space, a
Pareto front, a study kept in a database so that it resumes and can be shared.

    >>> from cdpr_ws.design import load_spec
    >>> from cdpr_ws.design_optimize import optimize
    >>> spec = load_spec("studies/design_craft.toml")                         # doctest: +SKIP
    >>> res = optimize(spec, ["sfw", "releasable_ge_6"], 96, "out/opt")      # doctest: +SKIP
    >>> [row["id"] for row in res.pareto]                                     # doctest: +SKIP

Optuna (``optuna``, the ``design`` extra) proposes the designs: TPE, CMA-ES (``cmaes``),
NSGA-II or a Gaussian-process sampler (``gp``, needs torch), seeded. Each batch of
proposals is evaluated through an executor (:mod:`cdpr_ws.executor`: local processes or
Dask) by the design sweep (:func:`cdpr_ws.design.run_sweep`, into ``evaluations/``),
and told back in proposal order, so the same seed and batch give the same study.

* **Constraints.** A proposal outside the spec's geometric constraints (linear,
  ``min_distance``, ``within``) is told *pruned* and not evaluated; it does not count
  in the budget. A ``task_box`` that must lie in the SFW is an Optuna constraint
  (``Trial.set_constraint``: the points of the box outside the design's SFW, feasible
  at 0), which TPE, NSGA-II and GP take into account.
* **Budget.** Exactly ``budget`` designs are evaluated (failed ones included), unless
  more than :data:`MAX_REJECTED` proposals per budgeted design fall outside the
  constraints.
* **Storage.** ``sqlite:///DIR/study.db`` by default, any Optuna storage URL otherwise.
  A study remembers its spec digest, objectives, sampler and seed; resuming with other
  ones is refused. Trials left running by a process that died on this host are
  evaluated (or found in ``evaluations/``) and told on resume: no design twice.
* **Outputs.** ``history.csv`` (one row per evaluated trial: objectives, feasibility,
  the Pareto flag and every metric), ``pareto.csv`` (its feasible non-dominated rows),
  ``pareto/<id>.toml`` (their robot files), ``best.toml`` (one objective),
  ``optimize.json``.
"""

from __future__ import annotations

import datetime
import math
import os
import socket
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import io as cdpr_io
from .design import (
    RESULTS_NAME,
    DesignSpec,
    csv_text,
    design_id,
    evaluate_robot,
    metric_unit,
    objective_names,
    objective_value,
    read_results,
    rsfw_fraction,
    run_sweep,
)
from .errors import DataFileError, InputError, UnknownNameError
from .executor import Executor, LocalExecutor
from .extras import require

__all__ = [
    "SAMPLERS",
    "Objective",
    "OptimizeResult",
    "non_dominated",
    "optimize",
    "parse_objective",
]

SAMPLERS = ("tpe", "cmaes", "nsga2", "gp")
"""Optuna samplers: TPE (default), CMA-ES (one objective, no task box), NSGA-II, and a
Gaussian process (Optuna's GPSampler, which needs torch)."""

EVALUATIONS_DIR = "evaluations"
"""Subfolder with the sweep table (results.csv, robots/) of every design evaluated."""
STUDY_DB = "study.db"
HISTORY_NAME = "history.csv"
PARETO_NAME = "pareto.csv"
PARETO_DIR = "pareto"
BEST_NAME = "best.toml"
RESULT_NAME = "optimize.json"
FORMAT = "cdpr_ws.design_optimize"

MAX_REJECTED = 50
"""Most proposals outside the geometric constraints per budgeted design before giving
up (the constraints then leave too little of the box for the sampler)."""

SETTINGS = ("spec_digest", "objectives", "sampler", "seed", "floor")
"""What a study records and a resumed run must repeat (else it is refused)."""


@dataclass(frozen=True)
class Objective:
    """One objective: a name of :func:`cdpr_ws.design.objective_names` and a sense."""

    name: str
    maximize: bool = True

    @property
    def direction(self) -> str:
        """Optuna's spelling of the sense: ``maximize`` or ``minimize``."""
        return "maximize" if self.maximize else "minimize"

    @property
    def label(self) -> str:
        """``name:max`` or ``name:min`` (the CLI's spelling)."""
        return f"{self.name}:{'max' if self.maximize else 'min'}"


def parse_objective(text: str | Objective, spec: DesignSpec) -> Objective:
    """``NAME``, ``NAME:max`` or ``NAME:min`` as an :class:`Objective` (NAME maximised
    by default).

    Raises:
        UnknownNameError: NAME is not an objective of this spec.
        InputError: the sense is neither min nor max.
    """
    if isinstance(text, Objective):
        name, sense = text.name, "max" if text.maximize else "min"
    else:
        name, _, sense = str(text).partition(":")
        sense = sense or "max"
    if name not in objective_names(spec):
        raise UnknownNameError("design objective", name, objective_names(spec))
    if sense not in ("min", "max"):
        raise InputError(f"objective {text!r}: the sense after ':' is min or max, got {sense!r}")
    return Objective(name, sense == "max")


def non_dominated(values: np.ndarray, maximize: Sequence[bool]) -> np.ndarray:
    """Boolean mask of the rows of ``values`` (n, k) that no other row dominates (at
    least as good in every objective, better in one), each column maximised or
    minimised as ``maximize`` says. Equal rows do not dominate each other."""
    v = np.asarray(values, dtype=float) * np.where(np.asarray(maximize), 1.0, -1.0)
    n = v.shape[0]
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        geq = np.all(v >= v[i], axis=1)
        gt = np.any(v > v[i], axis=1)
        keep[i] = not np.any(geq & gt)
    return keep


@dataclass(frozen=True)
class OptimizeResult:
    """What :func:`optimize` found.

    Attributes:
        objectives: the objectives.
        history: one row per evaluated trial (``history.csv``), by trial number.
        pareto: the feasible non-dominated rows (``pareto.csv``).
        best, best_row, best_value: with one objective, the best design's values, its
            row and objective (the earliest trial of the best value); with several,
            those of the Pareto design best in the first objective.
        base_row: the base robot's row on the same grid; base_objectives: its value of
            each objective.
        evaluations: designs evaluated in the study. pruned: proposals outside the
            geometric constraints (not evaluated).
        warnings: lines the caller should show (a floor no design meets).
        out: the folder. storage: the study's storage URL. study_name: its name.
    """

    objectives: tuple[Objective, ...]
    history: list[dict[str, Any]]
    pareto: list[dict[str, Any]]
    best: dict[str, float]
    best_row: dict[str, Any]
    best_value: float
    base_row: dict[str, Any]
    base_objectives: dict[str, float]
    evaluations: int
    pruned: int
    warnings: tuple[str, ...]
    out: Path
    storage: str
    study_name: str


def _sampler(
    name: str, seed: int, objectives: Sequence[Objective], spec: DesignSpec, population: int
) -> Any:
    optuna = require("optuna", "cdpr-ws design optimize", "design")
    constrained = spec.task_box is not None  # told with Trial.set_constraint
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=population)
    if name == "cmaes":
        if len(objectives) > 1:
            raise InputError(
                "--sampler cmaes optimises one objective; give tpe, nsga2 or gp for several"
            )
        if constrained:
            raise InputError(
                f"--sampler cmaes: Optuna's CMA-ES takes no constraints, and {spec.source} "
                "has a task_box; give tpe, nsga2 or gp"
            )
        require("cmaes", "--sampler cmaes (Optuna's CmaEsSampler)", "design")
        return optuna.samplers.CmaEsSampler(seed=seed, popsize=population)
    if name == "gp":
        require("torch", "--sampler gp (Optuna's GPSampler)", "gp")
        require("scipy", "--sampler gp (Optuna's GPSampler)", "gp")
        return optuna.samplers.GPSampler(seed=seed)
    raise UnknownNameError("optimiser sampler", name, SAMPLERS)


def _batch_seed(seed: int, trials: int) -> int:
    """The sampler's seed for a batch that starts with ``trials`` trials in the study."""
    return int(np.random.SeedSequence([int(seed), int(trials)]).generate_state(1)[0])


def _constraints(spec: DesignSpec, row: dict[str, Any] | None) -> dict[str, float]:
    """The Optuna constraints of an evaluated row (<= 0 is feasible; None: a proposal
    outside the geometric constraints, infeasible)."""
    if spec.task_box is None:
        return {}
    return {"task_box_outside": 1.0 if row is None else float(row["task_box_outside"])}


def _set_constraints(trial: Any, values: dict[str, float]) -> None:
    for key, value in values.items():
        trial.set_constraint(key, value)
    trial.set_user_attr("constraints", list(values.values()))


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _dead(owner: str) -> bool:
    """Whether ``owner`` (host:pid) is a process of this host that no longer runs."""
    host, _, pid = owner.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    if int(pid) == os.getpid():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


ORPHAN_AGE = 10.0
"""A running trial with no owner and older than this [s] was left by a process killed
between Optuna's ``ask`` and recording its owner (milliseconds apart), and is finished
on resume; a younger one may be another host's, just asked: the resume waits until it
is this old, then looks again (the hosts' clocks are assumed within this of each
other)."""


def _adoptable(study: Any) -> tuple[list[Any], float]:
    """The running trials this process should finish (their owner is a dead process of
    this host, or they have none and are :data:`ORPHAN_AGE` old), and how long [s] the
    youngest owner-less one still has to wait."""
    from optuna.trial import TrialState

    now = datetime.datetime.now()
    out, wait = [], 0.0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = t.user_attrs.get("owner")
        if owner is not None:
            if _dead(str(owner)):
                out.append(t)
            continue
        start = t.datetime_start
        age = ORPHAN_AGE if start is None else (now - start).total_seconds()
        if age >= ORPHAN_AGE:
            out.append(t)
        else:
            wait = max(wait, ORPHAN_AGE - age)
    return out, wait


def _open_study(
    spec: DesignSpec,
    objectives: tuple[Objective, ...],
    storage: str,
    name: str,
    sampler: Any,
    settings: dict[str, Any],
) -> tuple[Any, bool]:
    """The study (created, or loaded and checked against ``settings``), and whether it
    is new."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    except KeyError:
        study = None
    except Exception as err:  # a bad URL, a database that cannot be opened
        raise InputError(f"--storage {storage}: cannot open the study: {err}") from err
    if study is None:
        study = optuna.create_study(
            study_name=name,
            storage=storage,
            sampler=sampler,
            directions=[o.direction for o in objectives],
        )
        for key, value in settings.items():
            study.set_user_attr(key, value)
        study.set_user_attr("format", FORMAT)
        return study, True
    old = study.user_attrs
    if old.get("format") != FORMAT:
        raise InputError(f"{storage}: study {name!r} is not a cdpr-ws design study")
    for key in SETTINGS:
        if old.get(key) != settings.get(key):
            what = {"spec_digest": "spec (digest)", "objectives": "objectives"}.get(key, key)
            raise InputError(
                f"{storage}: study {name!r} was run with {what} {old.get(key)!r}, not "
                f"{settings.get(key)!r}; give the same options, or another --out"
            )
    return study, False


def optimize(
    spec: DesignSpec,
    objectives: Sequence[str | Objective] | str,
    budget: int,
    out: str | Path,
    *,
    sampler: str = "tpe",
    seed: int = 0,
    floor: float = 0.5,
    population: int | None = None,
    batch: int | None = None,
    storage: str | None = None,
    study_name: str | None = None,
    x0: dict[str, float] | None = None,
    executor: Executor | None = None,
    progress: Callable[[int, int], object] | None = None,
) -> OptimizeResult:
    """Optimise ``objectives`` over the spec's box under its constraints with Optuna.

    Args:
        objectives: names (``sfw``, ``releasable_ge_6:max``, ``capacity_q1``, ...; see
            :func:`parse_objective`), one or several.
        budget: designs to evaluate (>= 1), over the whole study (a resumed study
            counts what it already holds).
        sampler: one of :data:`SAMPLERS`.
        seed: the sampler's seed.
        floor: the rsfw fraction floor of the ``sfw_rsfw_floor`` objective.
        population: NSGA-II's population and CMA-ES's popsize (default max(8, 2 d),
            capped at budget // 3 and at least 4).
        batch: designs proposed and evaluated at once (default: the executor's
            workers); the study is a function of spec, objectives, sampler, seed and
            batch.
        storage: an Optuna storage URL (default ``sqlite:///OUT/study.db``).
        study_name: default the spec's name.
        x0: a design the study starts with (e.g. the best of a sweep).
        executor: where designs run (default: local processes on every core).
        progress: called with (designs evaluated, budget) after each batch.

    Raises:
        UnknownNameError, InputError: an unknown objective or sampler, a budget < 1, a
            sampler that cannot take the objectives or the constraints, a study of the
            folder run with other settings.
        MissingExtraError: optuna (or cmaes, torch) is not installed.
    """
    optuna = require("optuna", "cdpr-ws design optimize", "design")
    if isinstance(objectives, str):
        objectives = [objectives]
    objs = tuple(parse_objective(o, spec) for o in objectives)
    if not objs:
        raise InputError("give at least one --objective")
    names = [o.name for o in objs]
    if len(set(names)) < len(names):
        raise InputError(f"an objective is given twice: {', '.join(names)}")
    if budget < 1:
        raise InputError(f"--budget must be >= 1 design, got {budget}")
    d = len(spec.parameters)
    if population is None:
        population = max(4, min(max(8, 2 * d), max(budget // 3, 4)))
    if population < 2:
        raise InputError(f"--population must be >= 2, got {population}")
    folder = Path(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataFileError(f"{folder}: cannot create the folder: {err}") from err
    storage = storage or f"sqlite:///{(folder / STUDY_DB).resolve()}"
    name = study_name or spec.name
    settings = {
        "spec_digest": spec.digest(),
        "spec": spec.source,
        "objectives": [o.label for o in objs],
        "sampler": sampler,
        "seed": seed,
        "floor": floor if "sfw_rsfw_floor" in names else None,
        "parameters": list(spec.names),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        opt_sampler = _sampler(sampler, seed, objs, spec, population)
        study, new = _open_study(spec, objs, storage, name, opt_sampler, settings)
        if new and x0 is not None:
            study.enqueue_trial(spec.check_values(x0))
        own = executor is None
        ex = LocalExecutor() if own else executor
        batch = int(batch or ex.workers)
        if batch < 1:
            raise InputError(f"--batch must be >= 1, got {batch}")
        try:

            def reseed(trials: int) -> Any:
                return _sampler(sampler, _batch_seed(seed, trials), objs, spec, population)

            _run(spec, objs, study, budget, batch, folder, ex, floor, progress, reseed)
        finally:
            if own:
                ex.close()
    return _finish(spec, objs, study, folder, storage, name, floor, budget, sampler, seed, batch)


def _distributions(spec: DesignSpec) -> dict[str, Any]:
    import optuna

    return {
        p.name: optuna.distributions.FloatDistribution(p.lower, p.upper) for p in spec.parameters
    }


def _run(
    spec: DesignSpec,
    objs: tuple[Objective, ...],
    study: Any,
    budget: int,
    batch: int,
    folder: Path,
    ex: Executor,
    floor: float,
    progress: Callable[[int, int], object] | None,
    reseed: Callable[[int], Any],
) -> None:
    """Ask, evaluate and tell batches until ``budget`` designs are in the study.

    Before each batch the sampler is made anew, seeded from the seed and the number of
    trials the study holds (:func:`_batch_seed`): a sampler keeps no state of its own
    but its random generator (TPE, NSGA-II and CMA-ES keep theirs in the study), so a
    resumed study goes on with new proposals instead of replaying the first ones, and
    a study interrupted between batches ends as the uninterrupted one."""
    from optuna.trial import Trial, TrialState

    dists = _distributions(spec)
    owner = _owner()
    # trials left running by a process of this host that died: finish them first
    frozen, wait = _adoptable(study)
    if wait > 0.0:  # an owner-less trial too young to tell: another host's, or orphaned
        time.sleep(wait)
        frozen, _ = _adoptable(study)
    rejected = 0
    seen = {t.user_attrs.get("id") for t in study.get_trials(deepcopy=False)}
    adopt = []
    for t in frozen:
        trial = Trial(study, t._trial_id)
        trial.set_user_attr("owner", owner)
        if "id" not in t.user_attrs:  # killed before its checks: check it now
            if any(n not in t.params for n in spec.names):  # killed while drawing them
                trial.set_user_attr("violates", "killed before its parameters were drawn")
                _set_constraints(trial, _constraints(spec, None))
                study.tell(trial, state=TrialState.PRUNED)
                continue
            values = {n: float(t.params[n]) for n in spec.names}
            broken = _violated(spec, values)
            if broken:
                trial.set_user_attr("violates", broken)
                _set_constraints(trial, _constraints(spec, None))
                study.tell(trial, state=TrialState.PRUNED)
                continue
            trial.set_user_attr("id", design_id(values))
            seen.add(design_id(values))
        adopt.append(trial)
    while True:
        study.sampler = reseed(len(study.get_trials(deepcopy=False)))
        used = len(
            study.get_trials(
                deepcopy=False,
                states=(TrialState.COMPLETE, TrialState.FAIL, TrialState.RUNNING),
            )
        )
        room = budget - used
        todo: list[tuple[Any, dict[str, float]]] = [
            (t, {n: float(t.params[n]) for n in spec.names}) for t in adopt
        ]
        adopt = []
        while len(todo) < batch and room > 0:
            trial = study.ask(dists)
            values = {n: float(trial.params[n]) for n in spec.names}
            broken = _violated(spec, values)
            if not broken and design_id(values) in seen:
                broken = "a design already in the study"
            if broken:
                trial.set_user_attr("violates", broken)
                _set_constraints(trial, _constraints(spec, None))
                study.tell(trial, state=TrialState.PRUNED)
                rejected += 1
                if rejected > MAX_REJECTED * budget:
                    raise InputError(
                        f"{rejected} proposals fell outside the constraints of "
                        f"{spec.source or spec.name} ({broken}); widen them or the bounds"
                    )
                continue
            trial.set_user_attr("owner", owner)
            trial.set_user_attr("id", design_id(values))
            seen.add(design_id(values))
            todo.append((trial, values))
            room -= 1
        if not todo:
            return
        res = run_sweep(
            spec,
            [v for _, v in todo],
            folder / EVALUATIONS_DIR,
            executor=ex,
            meta={"optimiser": "optuna", "study": study.study_name},
            indices=[t.number for t, _ in todo],
        )
        rows = {r["id"]: r for r in res.rows}
        for trial, values in todo:  # in proposal order: the study does not depend on timing
            row = rows[design_id(values)]
            vals = [objective_value(spec, o.name, row, floor) for o in objs]
            if row.get("status") != "ok" or not all(math.isfinite(v) for v in vals):
                trial.set_user_attr("error", str(row.get("error", "")) or "not finite")
                study.tell(trial, state=TrialState.FAIL)
                continue
            _set_constraints(trial, _constraints(spec, row))
            study.tell(trial, vals)
        _write_history(spec, objs, study, folder, floor)
        if progress is not None:
            progress(budget - max(room, 0), budget)


def _violated(spec: DesignSpec, values: dict[str, float]) -> str:
    """The spec fields of the geometric constraints ``values`` violates ("" if none)."""
    arrays = spec.arrays(values)
    return ", ".join(c.where for c in spec.constraints if not c.holds(values, arrays))


def _history(
    spec: DesignSpec, objs: tuple[Objective, ...], study: Any, folder: Path, floor: float
) -> tuple[list[str], list[dict[str, Any]]]:
    """The columns and rows of history.csv: one per evaluated trial, with the Pareto flag."""
    from optuna.trial import TrialState

    path = folder / EVALUATIONS_DIR / RESULTS_NAME
    table = {r["id"]: r for r in read_results(path)} if path.is_file() else {}
    metrics = [c for c in spec.columns() if c not in ("index", "id", *spec.names)]
    metrics = [c for c in metrics if c not in ("status", "error")]
    names = [o.name for o in objs]
    cols = ["trial", "id", *spec.names, "status", "error", *names, "feasible", "pareto"]
    if len(objs) == 1:
        cols.append("best_so_far")
    cols += [c for c in metrics if c not in cols]
    rows: list[dict[str, Any]] = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL)):
        did = t.user_attrs.get("id", design_id(t.params))
        base = table.get(did, {"status": "error", "error": t.user_attrs.get("error", "")})
        row = {c: base.get(c, math.nan) for c in metrics}
        row.update(trial=t.number, id=did, status=base.get("status", "error"))
        row["error"] = base.get("error", "")
        row.update({n: float(t.params[n]) for n in spec.names})
        vals = [objective_value(spec, o.name, base, floor) for o in objs]
        row.update(dict(zip(names, vals, strict=True)))
        cons = t.user_attrs.get("constraints", [])
        ok = t.state == TrialState.COMPLETE and all(math.isfinite(v) for v in vals)
        row["feasible"] = int(ok and all(c <= 0.0 for c in cons))
        rows.append(row)
    rows.sort(key=lambda r: r["trial"])
    feas = [r for r in rows if r["feasible"]]
    if feas:
        mask = non_dominated(
            np.array([[r[n] for n in names] for r in feas]), [o.maximize for o in objs]
        )
        front = {r["trial"] for r, k in zip(feas, mask, strict=True) if k}
    else:
        front = set()
    best = math.nan
    for r in rows:
        r["pareto"] = int(r["trial"] in front)
        if len(objs) == 1:
            if r["feasible"]:
                v = r[names[0]]
                better = v > best if objs[0].maximize else v < best
                best = v if math.isnan(best) or better else best
            r["best_so_far"] = best
    return cols, rows


def _write_history(
    spec: DesignSpec, objs: tuple[Objective, ...], study: Any, folder: Path, floor: float
) -> tuple[list[str], list[dict[str, Any]]]:
    cols, rows = _history(spec, objs, study, folder, floor)
    with cdpr_io.AtomicGroup() as group:
        with group.open(folder / HISTORY_NAME, "w") as f:
            f.write(csv_text(cols, rows))
        with group.open(folder / PARETO_NAME, "w") as f:
            f.write(csv_text(cols, [r for r in rows if r["pareto"]]))
    return cols, rows


def _finish(
    spec: DesignSpec,
    objs: tuple[Objective, ...],
    study: Any,
    folder: Path,
    storage: str,
    name: str,
    floor: float,
    budget: int,
    sampler: str,
    seed: int,
    batch: int,
) -> OptimizeResult:
    from optuna.trial import TrialState

    _, rows = _write_history(spec, objs, study, folder, floor)
    pareto = [r for r in rows if r["pareto"]]
    pruned = len(study.get_trials(deepcopy=False, states=(TrialState.PRUNED,)))
    notes: list[str] = []
    if not rows:
        raise InputError(f"the study {name!r} holds no evaluated design")
    if not pareto:
        why = "every one failed" if not any(r["status"] == "ok" for r in rows) else None
        why = why or "none satisfies the constraints (task_box)"
        notes.append(f"no feasible design among the {len(rows)} evaluated: {why}")
    names = [o.name for o in objs]
    if "sfw_rsfw_floor" in names:
        ok = [r for r in rows if r["status"] == "ok"]
        fracs = [rsfw_fraction(r) for r in ok]
        if ok and max(fracs) < floor:
            notes.append(
                f"no design of the {len(ok)} evaluated meets the floor min_k rsfw_k / sfw "
                f">= {floor:g} (the best reaches {max(fracs):.3g}); sfw_rsfw_floor is then "
                "minus the shortfall, not an SFW volume"
            )
    first = objs[0]
    pool = pareto or [r for r in rows if r["status"] == "ok"] or rows
    key = first.name

    def rank(r: dict[str, Any]) -> tuple[float, int]:
        v = float(r[key]) if math.isfinite(float(r[key])) else -math.inf
        return (v if first.maximize else -v, -r["trial"])

    top = max(pool, key=rank)
    best = {n: float(top[n]) for n in spec.names}
    robots = folder / PARETO_DIR
    robots.mkdir(exist_ok=True)
    for r in pareto:
        values = {n: float(r[n]) for n in spec.names}
        cdpr_io.write_text(robots / f"{r['id']}.toml", spec.robot(values).to_toml())
    base_row = evaluate_robot(spec, spec.base)
    base_objectives = {o.name: objective_value(spec, o.name, base_row, floor) for o in objs}
    if len(objs) == 1 and pareto:
        cdpr_io.write_text(folder / BEST_NAME, spec.robot(best).to_toml())
    cdpr_io.write_json(
        folder / RESULT_NAME,
        {
            "format": FORMAT,
            "spec": spec.source,
            "spec_digest": spec.digest(),
            "objectives": [o.label for o in objs],
            "units": {o.name: metric_unit(o.name) for o in objs},
            "sampler": sampler,
            "seed": seed,
            "batch": batch,
            "budget": budget,
            "floor": floor if "sfw_rsfw_floor" in names else None,
            "storage": storage,
            "study_name": name,
            "evaluations": len(rows),
            "failed": sum(r["status"] != "ok" for r in rows),
            "pruned": pruned,
            "pareto": [r["id"] for r in pareto],
            "best": {"id": top["id"], "values": best, "objective": top[key]},
            "best_row": {k: v for k, v in top.items()},
            "base_row": base_row,
            "base_objectives": base_objectives,
            "warnings": notes,
        },
    )
    return OptimizeResult(
        objectives=objs,
        history=rows,
        pareto=pareto,
        best=best,
        best_row=top,
        best_value=float(top[key]),
        base_row=base_row,
        base_objectives=base_objectives,
        evaluations=len(rows),
        pruned=pruned,
        warnings=tuple(notes),
        out=folder,
        storage=storage,
        study_name=name,
    )
