"""Single-pose tension distribution for a 1 kHz control loop (redundancy 2).

:class:`RealtimeSolver` computes the same minimum-|tau|^2 solution as
``solve_tensions(method="polygon")`` for one pose at a time, W(x) included. The whole
computation, from the pose to the tensions, is one CasADi function
(:func:`build_realtime_function`):

1. W(x), w = w_g(x) (or a given wrench), tau_p and an orthonormal N (the symbolic
   decomposition of :meth:`cdpr_ws.model.Model._build_tda`), and from them the 2m
   constraint lines ``a_j . lam <= c_j`` of :func:`cdpr_ws.lambda_space.halfplanes`;
2. the exact minimum-norm point of the feasibility polygon by a branch-free search over
   2m + 1 candidates: the origin, and on each line j the least-norm point of its
   feasible interval. With ``lam = p_j + t d_j`` (p_j the foot of the perpendicular from
   the origin, d_j the unit direction of the line), every other line l bounds t from
   above or below by ``(c_l - a_l . p_j) / (a_l . d_j)``; a line parallel to j
   (``|a_l . d_j| <= PARALLEL_TOL |a_l|``) bounds nothing and instead invalidates the
   candidate when it excludes the whole line. The candidate is
   ``t = clip(0, t_lo, t_hi)``. This is O(m^2) work, the same line-interval search as
   the batched :func:`cdpr_ws.lambda_space.min_norm_point`, but over all 2m lines
   rather than only the ones the origin violates, so that it has no data-dependent
   branch;
3. the feasible candidate (every slack <= FEAS_TOL) of least norm wins, through
   ``if_else`` chains; a NaN or infinite input (other than t_max = +inf) makes the
   pose not found.

It is compiled to C once per robot (cached on disk) and called through
``Function.buffer()``: one C call per solve. When the fast decomposition is
inaccurate at a pose (``err`` >= ``DECOMP_TOL``: the first six columns of W
near-singular), the solve is redone by a second compiled function, the same search on a
branch-free Householder QR of W^T (:func:`householder_tda`); only where that is
inaccurate too (W of rank < 6) by the numpy path (:func:`decompose`, then
:func:`min_norm_point`).
"""

from __future__ import annotations

import threading
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InputError
from ..lambda_space import (
    DECOMP_TOL,
    FEAS_TOL,
    PARALLEL_TOL,
    decompose,
    halfplanes,
    min_norm_point,
)
from ..model import CodegenWarning, compile_functions, get_model
from ..robot import Robot

__all__ = ["RealtimeResult", "RealtimeSolver", "build_realtime_function", "householder_tda"]


@dataclass(frozen=True)
class RealtimeResult:
    """One pose's solution.

    Attributes:
        tau: tensions (m,) [N], NaN when not found.
        lam: null-space coordinates (2,) [N], NaN when not found.
        found: a feasible tension vector exists.
        W: the wrench matrix at the pose (6, m).
        w_ext: the external wrench used (6,) [N, N m].
        tau_p: pseudo-inverse tensions (m,) [N].
        N: orthonormal null-space basis (m, 2).
    """

    tau: np.ndarray
    lam: np.ndarray
    found: bool
    W: np.ndarray
    w_ext: np.ndarray
    tau_p: np.ndarray
    N: np.ndarray


def householder_tda(w_flat: ca.SX, w: ca.SX, m: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(tau_p (m), N (2m, row-major m x 2), err) from W and w by a Householder QR of
    W^T, symbolically and branch-free: the robust decomposition for poses where the
    fast one (W_a^{-1} W_b, :meth:`cdpr_ws.model.Model._build_tda`) is inaccurate.

    W^T = Q R (Q m x m orthogonal, R 6 x 6 upper triangular in its first rows): the
    last r = m - 6 columns of Q span ker W, and tau_p = Q_1 y with R^T y = -w (forward
    substitution) is the minimum-norm solution of W tau = -w. ``err`` is the same
    accuracy measure as the fast decomposition's (|W N|, |W tau_p + w| / (1 + |w|),
    |N^T tau_p| / (1 + |tau_p|)).
    """
    wm = ca.reshape(w_flat, m, 6).T  # 6 x m (w_flat is W row-major)
    a = [[wm[j, i] for j in range(6)] for i in range(m)]  # A = W^T, m x 6
    q = [[ca.SX(1.0 if i == j else 0.0) for j in range(m)] for i in range(m)]
    for j in range(6):
        col = [a[i][j] for i in range(j, m)]
        norm = ca.sqrt(sum(c * c for c in col))
        alpha = ca.if_else(col[0] >= 0, -norm, norm)
        v = [col[0] - alpha, *col[1:]]
        vv = sum(c * c for c in v)
        beta = ca.if_else(vv > 0, 2.0 / ca.if_else(vv > 0, vv, 1.0), 0.0)
        for c in range(j, 6):  # A[j:, c] -= beta v (v . A[j:, c])
            d = beta * sum(v[i] * a[j + i][c] for i in range(len(v)))
            for i in range(len(v)):
                a[j + i][c] = a[j + i][c] - d * v[i]
        for row in q:  # Q[:, j:] -= beta (Q[:, j:] v) v^T
            d = beta * sum(row[j + i] * v[i] for i in range(len(v)))
            for i in range(len(v)):
                row[j + i] = row[j + i] - d * v[i]
    # R^T y = -w (R = A[:6, :6] upper triangular)
    y: list = []
    for i in range(6):
        acc = -w[i] - sum(a[k][i] * y[k] for k in range(i))
        y.append(acc / a[i][i])
    qm = ca.vertcat(*[ca.horzcat(*row) for row in q])  # m x m
    tau_p = qm[:, :6] @ ca.vertcat(*y)
    nb = qm[:, 6:]
    err_n = ca.mmax(ca.fabs(wm @ nb))
    err_t = ca.mmax(ca.fabs(wm @ tau_p + w)) / (1 + ca.mmax(ca.fabs(w)))
    err_p = ca.mmax(ca.fabs(nb.T @ tau_p)) / (1 + ca.mmax(ca.fabs(tau_p)))
    err = ca.fmax(ca.fmax(err_n, err_t), err_p)
    return tau_p, ca.reshape(nb.T, 2 * m, 1), err


def build_realtime_function(model, *, robust: bool = False) -> ca.Function:
    """The CasADi function ``rt(x, w_add, g_on, t_min, t_max)`` of a model with m = 8.

    Outputs: tau (m), lam (2), found (1, 0 or 1), W (6m, row-major), w (6), tau_p (m),
    N (2m, row-major m x 2), err (1). ``w = g_on w_g(x) + w_add``. ``robust``: the
    decomposition by :func:`householder_tda` instead of the model's fast one.
    """
    m = model.m
    x = ca.SX.sym("x", 6)
    w_add = ca.SX.sym("w_add", 6)
    g_on = ca.SX.sym("g_on")
    lo = ca.SX.sym("t_min", m)
    hi = ca.SX.sym("t_max", m)
    w_flat, w, tau_p, n_flat, err = model.f_tda_sym(x, w_add, g_on)
    if robust:
        tau_p, n_flat, err = householder_tda(w_flat, w, m)
    nb = ca.reshape(n_flat, 2, m).T  # m x 2
    rows = []  # (a_x, a_y, c, cable)
    for i in range(m):
        rows.append((nb[i, 0], nb[i, 1], hi[i] - tau_p[i], i))
        rows.append((-nb[i, 0], -nb[i, 1], tau_p[i] - lo[i], i))
    tol = FEAS_TOL

    def feasible(vx, vy):
        slack = ca.vertcat(*[ax * vx + ay * vy - c for ax, ay, c, _ in rows])
        return ca.mmax(slack) <= tol

    best_n = ca.SX(np.inf)
    best_x = ca.SX(np.nan)
    best_y = ca.SX(np.nan)

    def consider(vx, vy, valid):
        nonlocal best_n, best_x, best_y
        norm = vx * vx + vy * vy
        better = ca.logic_and(ca.logic_and(valid, feasible(vx, vy)), norm < best_n)
        best_n = ca.if_else(better, norm, best_n)
        best_x = ca.if_else(better, vx, best_x)
        best_y = ca.if_else(better, vy, best_y)

    consider(ca.SX(0), ca.SX(0), ca.SX(1))
    # On each line j, the feasible points are an interval of lam = p_j + t d_j (p_j the foot
    # of the perpendicular from the origin, d_j the unit direction); its least-norm point
    # is t = clip(0, t_lo, t_hi). The optimum is the least-norm of these candidates (the
    # same search as the batched solver, here for all 2m lines and branch-free).
    for ax, ay, c, _ in rows:
        n2 = ax * ax + ay * ay
        ok = n2 > PARALLEL_TOL**2
        inv = 1.0 / ca.sqrt(ca.if_else(ok, n2, 1))
        px, py = ax * c * inv * inv, ay * c * inv * inv
        dx, dy = -ay * inv, ax * inv
        t_lo, t_hi = ca.SX(-np.inf), ca.SX(np.inf)
        parallel_ok = ca.SX(1)
        for bx, by, cl, _ in rows:
            coef = bx * dx + by * dy
            rhs = cl - (bx * px + by * py)
            small = ca.fabs(coef) <= PARALLEL_TOL * ca.sqrt(bx * bx + by * by)
            ratio = rhs / ca.if_else(small, 1, coef)
            t_hi = ca.if_else(
                ca.logic_and(ca.logic_not(small), coef > 0), ca.fmin(t_hi, ratio), t_hi
            )
            t_lo = ca.if_else(
                ca.logic_and(ca.logic_not(small), coef < 0), ca.fmax(t_lo, ratio), t_lo
            )
            parallel_ok = ca.logic_and(parallel_ok, ca.logic_or(ca.logic_not(small), rhs >= -tol))
        t = ca.if_else(t_lo <= t_hi, ca.fmin(ca.fmax(0, t_lo), t_hi), 0.5 * (t_lo + t_hi))
        consider(px + t * dx, py + t * dy, ca.logic_and(ok, parallel_ok))
    # a NaN bound, pose or wrench makes nothing feasible (mmax would drop a NaN slack)
    # (v == v is simplified away symbolically, so test against the infinities instead)
    finite = ca.SX(1)
    for v in ca.vertsplit(ca.vertcat(x, w_add, g_on, lo)):
        finite = ca.logic_and(finite, ca.fabs(v) < np.inf)
    for v in ca.vertsplit(hi):
        finite = ca.logic_and(finite, v > -np.inf)  # +inf is a valid upper bound
    found = ca.logic_and(best_n < np.inf, finite)
    lam = ca.if_else(found, ca.vertcat(best_x, best_y), ca.DM.nan(2))
    tau = ca.if_else(found, tau_p + nb @ lam, ca.DM.nan(m))
    outs = [tau, lam, found, w_flat, w, tau_p, n_flat, err]
    return ca.Function(
        "cdpr_rt_tda_qr" if robust else "cdpr_rt_tda",
        [x, w_add, g_on, lo, hi],
        [ca.densify(ca.SX(o)) for o in outs],
        ["x", "w_add", "g_on", "t_min", "t_max"],
        ["tau", "lam", "found", "W", "w", "tau_p", "N", "err"],
    )


_FUNCTIONS: dict[tuple[str, bool, bool], tuple[ca.Function, bool]] = {}
_FUNCTIONS_LOCK = threading.Lock()


def _realtime_function(model, codegen: bool, robust: bool = False) -> tuple[ca.Function, bool]:
    """The (possibly compiled) real-time function of a model, built once per robot
    (``robust``: the one with the Householder decomposition)."""
    key = (model.robot.digest(), codegen, robust)
    with _FUNCTIONS_LOCK:
        if key not in _FUNCTIONS:
            fun = build_realtime_function(model, robust=robust)
            used = False
            if codegen:
                compiled = compile_functions([fun], model.robot.name)
                if compiled is not None:
                    fun, used = compiled[0][0], True
                else:
                    warnings.warn(
                        f"cdpr_ws: the real-time solver of robot {model.robot.name!r} could "
                        "not be compiled (no C compiler, or the build failed): running it "
                        "interpreted, several times slower (RealtimeSolver.codegen_used is "
                        "False)",
                        CodegenWarning,
                        stacklevel=4,
                    )
            _FUNCTIONS[key] = (fun, used)
        return _FUNCTIONS[key]


class RealtimeSolver:
    """Minimum-norm tension distribution at one pose, for m = 8 (r = 2).

    Args:
        robot: the robot; its bounds are the defaults.
        codegen: compile the solver to C (cached on disk; the first build of a robot
            takes a few seconds); falls back to the interpreted function.
    """

    def __init__(self, robot: Robot, *, codegen: bool = True) -> None:
        if robot.redundancy != 2:
            raise InputError(
                f"RealtimeSolver needs m = 8 cables (redundancy 2), "
                f"robot {robot.name!r} has m = {robot.m}"
            )
        self.robot = robot
        self.model = get_model(robot)
        self.m = m = robot.m
        self.t_min = robot.t_min.copy()
        self.t_max = robot.t_max.copy()
        self.function, self.codegen_used = _realtime_function(self.model, codegen)
        buf, self._trigger = self.function.buffer()
        self._in = [np.zeros(6), np.zeros(6), np.zeros(1), np.zeros(m), np.zeros(m)]
        self._out = [np.zeros(s) for s in (m, 2, 1, 6 * m, 6, m, 2 * m, 1)]
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        for i, v in enumerate(self._out):
            buf.set_res(i, memoryview(v))
        self._buf = buf  # keep the buffer alive
        # the robust (Householder) solve, for poses where the fast decomposition is
        # inaccurate: compiled too, with its own buffers on the same inputs
        self.robust_function, robust_used = _realtime_function(self.model, codegen, True)
        self.codegen_used = self.codegen_used and robust_used
        rbuf, self._robust_trigger = self.robust_function.buffer()
        self._robust_out = [np.zeros(s) for s in (m, 2, 1, 6 * m, 6, m, 2 * m, 1)]
        for i, v in enumerate(self._in):
            rbuf.set_arg(i, memoryview(v))
        for i, v in enumerate(self._robust_out):
            rbuf.set_res(i, memoryview(v))
        self._rbuf = rbuf

    def solve(
        self,
        pose: np.ndarray,
        t_min: np.ndarray | None = None,
        t_max: np.ndarray | None = None,
        w_ext: np.ndarray | None = None,
    ) -> RealtimeResult:
        """Tensions at ``pose`` (6,) [m, rad] with bounds (m,) [N]; w_ext default gravity.

        The inputs are trusted (no validation: this is the 1 kHz path); non-finite
        inputs give ``found = False``.
        """
        out = self._run(pose, t_min, t_max, w_ext)
        if out is None:  # W itself (near) rank-deficient
            return self._slow(w_ext)
        tau, lam, found, w_flat, w, tau_p, n_flat, _ = out
        return RealtimeResult(
            tau.copy(),
            lam.copy(),
            bool(found[0] > 0.5),
            w_flat.reshape(6, self.m).copy(),
            w.copy(),
            tau_p.copy(),
            n_flat.reshape(self.m, 2).copy(),
        )

    def solve_tau(
        self,
        pose: np.ndarray,
        t_min: np.ndarray | None = None,
        t_max: np.ndarray | None = None,
        w_ext: np.ndarray | None = None,
    ) -> tuple[np.ndarray, bool]:
        """(tau, found) of :meth:`solve` (the same numbers), without the result's other
        fields: a controller's period reads only these, and the six copies and two
        reshapes of a :class:`RealtimeResult` cost microseconds at 1 kHz."""
        out = self._run(pose, t_min, t_max, w_ext)
        if out is None:  # W itself (near) rank-deficient
            res = self._slow(w_ext)
            return res.tau, res.found
        return out[0].copy(), bool(out[2][0] > 0.5)

    def _run(self, pose, t_min, t_max, w_ext) -> list | None:
        """The compiled call's outputs for these inputs (the robust decomposition's where
        the fast one is inaccurate); None where both are: the caller solves slowly."""
        x, w_add, g_on, lo, hi = self._in
        x[:] = pose
        if w_ext is None:
            w_add[:] = 0.0
            g_on[0] = 1.0
        else:
            w_add[:] = w_ext
            g_on[0] = 0.0
        lo[:] = self.t_min if t_min is None else t_min
        hi[:] = self.t_max if t_max is None else t_max
        self._trigger()
        out = self._out
        if not out[7][0] < DECOMP_TOL:
            self._robust_trigger()
            out = self._robust_out
            if not out[7][0] < DECOMP_TOL:  # W itself (near) rank-deficient
                return None
        return out

    def _slow(self, w_ext: np.ndarray | None) -> RealtimeResult:
        """The same solve by the numpy path (QR fallback), for poses where the fast
        symbolic decomposition is inaccurate; one pose, no batch machinery."""
        x, _, _, lo, hi = self._in
        m = self.m
        nan = np.full(m, np.nan)
        if not (np.isfinite(x).all() and np.isfinite(lo).all() and not np.isnan(hi).any()):
            return RealtimeResult(
                nan,
                np.full(2, np.nan),
                False,
                np.full((6, m), np.nan),
                np.full(6, np.nan),
                nan,
                np.full((m, 2), np.nan),
            )
        W, w_g = self.model.statics_one(x)
        w = w_g if w_ext is None else np.asarray(w_ext, dtype=float)
        dec = decompose(W[None], w[None])
        if not dec.ok[0]:
            return RealtimeResult(
                nan, np.full(2, np.nan), False, W, w, nan, np.full((m, 2), np.nan)
            )
        a, c = halfplanes(dec.tau_p, dec.N, lo[None], hi[None])
        res = min_norm_point(a, c)
        found = bool(res.found[0])
        lam = res.lam[0]
        tau = dec.tau_p[0] + dec.N[0] @ lam if found else nan
        return RealtimeResult(tau, lam, found, W, w, dec.tau_p[0], dec.N[0])
