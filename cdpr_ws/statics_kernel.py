"""``Model.tda`` for robots without pulleys in hand-written C.

:meth:`cdpr_ws.model.Model.tda` gives, at each pose, the wrench matrix W (6 x m), the
total wrench w, the particular tensions tau_p and an orthonormal basis N of ker W, with
an error figure ``err`` (the formulas are those of :func:`cdpr_ws.model._tda_outputs`).
The CasADi expression graph of that decomposition, generated to C and evaluated through
``Function.map``, took about 3-4 us per pose: two thirds of a design's 0.1 m evaluation
(issue 23 §6), while the polygon classification that follows took 1.5 us. This module
computes the same quantities with the same formulas, pose by pose, in a loop of plain C:

* column i of W is [u_i; (R b_i) x u_i] with u_i = (a_i - p - R b_i) / |a_i - p - R b_i|
  and R = Rz(yaw) Ry(pitch) Rx(roll) (docs/conventions.md);
* w = w_g + 0 under gravity (w_g = [f; (R com) x f], f = (0, 0, -mass g)), or the given
  total wrench;
* [W_a^-1 W_b, W_a^-1 (-w)] by Gaussian elimination with partial pivoting (W_a: the
  first 6 columns);
* N: the columns [-W_a^-1 W_b e_j; e_j] orthonormalised by Gram-Schmidt;
  tau_p = tau0 - N N^T tau0 with tau0 = [W_a^-1 (-w); 0];
* err: max(|W N|, |W tau_p + w| / (1 + |w|), |N^T tau_p| / (1 + |tau_p|)) (max norms),
  inf when |W_a^-1 W_b| >= 1e8 or a pivot is 0: the caller redoes those poses by QR.

The results agree with the CasADi path to rounding (``tests/test_statics_kernel.py``:
1e-12 relative on W, tau_p and N, on CRAFT, on a rotated and offset robot, and on a
6-cable one). The source is compiled and cached like the polygon kernel
(:func:`cdpr_ws.model.compile_c_source`) and called through ctypes, which releases the
GIL. Without a compiler :func:`load` returns None and the CasADi path runs.
"""

from __future__ import annotations

import ctypes
import threading

import numpy as np

__all__ = ["MAX_CABLES", "SOURCE", "Tda", "load"]

MAX_CABLES = 16
"""Largest m the kernel takes (its per-pose arrays are on the stack)."""

SOURCE = r"""
#include <math.h>

#define MAXM 16

/* One pose per iteration. x (n, 6); a, b (m, 3); com (3); w_ext (n, 6) or NULL (gravity).
   Outputs: W (n, 6, m), w (n, 6), tau_p (n, m), nb (n, m, m - 6), err (n).
   Returns 0, or -1 when m is out of range. */
int cdpr_tda(int m, long n, const double *x, const double *a, const double *b,
             const double *com, double mass, double gravity, const double *w_ext,
             double *W, double *w, double *tau_p, double *nb, double *err) {
    if (m < 6 || m > MAXM) return -1;
    const int r = m - 6;
    double R[3][3], last[3] = {NAN, NAN, NAN};
    for (long k = 0; k < n; k++) {
        const double *xk = x + 6 * k;
        if (!(xk[3] == last[0] && xk[4] == last[1] && xk[5] == last[2])) {
            /* R = Rz Ry Rx, recomputed only when the orientation changes (a grid's
               poses share one) */
            double cr = cos(xk[3]), sr = sin(xk[3]);
            double cp = cos(xk[4]), sp = sin(xk[4]);
            double cy = cos(xk[5]), sy = sin(xk[5]);
            R[0][0] = cy * cp; R[0][1] = cy * sp * sr - sy * cr; R[0][2] = cy * sp * cr + sy * sr;
            R[1][0] = sy * cp; R[1][1] = sy * sp * sr + cy * cr; R[1][2] = sy * sp * cr - cy * sr;
            R[2][0] = -sp; R[2][1] = cp * sr; R[2][2] = cp * cr;
            last[0] = xk[3]; last[1] = xk[4]; last[2] = xk[5];
        }
        double Wk[6][MAXM];
        for (int i = 0; i < m; i++) {
            const double *bi = b + 3 * i, *ai = a + 3 * i;
            double rb[3], l[3];
            for (int q = 0; q < 3; q++) {
                rb[q] = R[q][0] * bi[0] + R[q][1] * bi[1] + R[q][2] * bi[2];
                l[q] = ai[q] - xk[q] - rb[q];
            }
            double len = sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
            double u[3] = {l[0] / len, l[1] / len, l[2] / len};
            Wk[0][i] = u[0];
            Wk[1][i] = u[1];
            Wk[2][i] = u[2];
            Wk[3][i] = rb[1] * u[2] - rb[2] * u[1];
            Wk[4][i] = rb[2] * u[0] - rb[0] * u[2];
            Wk[5][i] = rb[0] * u[1] - rb[1] * u[0];
        }
        double wk[6];
        if (w_ext) {
            for (int q = 0; q < 6; q++) wk[q] = w_ext[6 * k + q];
        } else {
            double f = -mass * gravity;
            double rc[3];
            for (int q = 0; q < 3; q++)
                rc[q] = R[q][0] * com[0] + R[q][1] * com[1] + R[q][2] * com[2];
            wk[0] = 0.0;
            wk[1] = 0.0;
            wk[2] = f;
            wk[3] = rc[1] * f;  /* rc x (0, 0, f) */
            wk[4] = -rc[0] * f;
            wk[5] = 0.0;
        }
        /* [W_a | W_b, -w] reduced by partial pivoting: sol (6, r + 1) */
        double A[6][6], S[6][MAXM - 5];
        for (int q = 0; q < 6; q++) {
            for (int c = 0; c < 6; c++) A[q][c] = Wk[q][c];
            for (int j = 0; j < r; j++) S[q][j] = Wk[q][6 + j];
            S[q][r] = -wk[q];
        }
        int singular = 0;
        for (int c = 0; c < 6; c++) {
            int piv = c;
            double best = fabs(A[c][c]);
            for (int q = c + 1; q < 6; q++)
                if (fabs(A[q][c]) > best) { best = fabs(A[q][c]); piv = q; }
            if (!(best > 0.0)) { singular = 1; break; }
            if (piv != c) {
                for (int t = 0; t < 6; t++) {
                    double s = A[c][t]; A[c][t] = A[piv][t]; A[piv][t] = s;
                }
                for (int t = 0; t <= r; t++) {
                    double s = S[c][t]; S[c][t] = S[piv][t]; S[piv][t] = s;
                }
            }
            for (int q = c + 1; q < 6; q++) {
                double f = A[q][c] / A[c][c];
                if (f == 0.0) continue;
                for (int t = c; t < 6; t++) A[q][t] -= f * A[c][t];
                for (int t = 0; t <= r; t++) S[q][t] -= f * S[c][t];
            }
        }
        double *Wout = W + 6 * m * k, *wout = w + 6 * k, *tout = tau_p + m * k;
        double *nout = nb + m * r * k;
        for (int q = 0; q < 6; q++) {
            wout[q] = wk[q];
            for (int i = 0; i < m; i++) Wout[q * m + i] = Wk[q][i];
        }
        if (singular) {
            for (int i = 0; i < m; i++) tout[i] = NAN;
            for (int t = 0; t < m * r; t++) nout[t] = NAN;
            err[k] = INFINITY;
            continue;
        }
        for (int c = 5; c >= 0; c--)
            for (int t = 0; t <= r; t++) {
                double s = S[c][t];
                for (int q = c + 1; q < 6; q++) s -= A[c][q] * S[q][t];
                S[c][t] = s / A[c][c];
            }
        /* N by Gram-Schmidt on [-sol_j; e_j] */
        double Nb[MAXM][MAXM - 6 + 1];
        double big = 0.0;
        for (int j = 0; j < r; j++) {
            double e[MAXM];
            for (int q = 0; q < 6; q++) {
                double v = fabs(S[q][j]);
                if (!(v <= big)) big = v; /* NaN stays NaN: err is then inf */
                e[q] = -S[q][j];
            }
            for (int q = 0; q < r; q++) e[6 + q] = q == j ? 1.0 : 0.0;
            for (int p = 0; p < j; p++) {
                double d = 0.0;
                for (int i = 0; i < m; i++) d += Nb[i][p] * e[i];
                for (int i = 0; i < m; i++) e[i] -= d * Nb[i][p];
            }
            double nn = 0.0;
            for (int i = 0; i < m; i++) nn += e[i] * e[i];
            nn = sqrt(nn);
            for (int i = 0; i < m; i++) Nb[i][j] = e[i] / nn;
        }
        double t0[MAXM];
        for (int q = 0; q < 6; q++) t0[q] = S[q][r];
        for (int q = 6; q < m; q++) t0[q] = 0.0;
        double tp[MAXM];
        for (int i = 0; i < m; i++) tp[i] = t0[i];
        for (int j = 0; j < r; j++) {
            double d = 0.0;
            for (int i = 0; i < m; i++) d += Nb[i][j] * t0[i];
            for (int i = 0; i < m; i++) tp[i] -= Nb[i][j] * d;
        }
        double err_n = 0.0, err_t = 0.0, wmax = 0.0;
        for (int q = 0; q < 6; q++) {
            double s = wk[q];
            for (int i = 0; i < m; i++) s += Wk[q][i] * tp[i];
            err_t = fmax(err_t, fabs(s));
            wmax = fmax(wmax, fabs(wk[q]));
            for (int j = 0; j < r; j++) {
                double d = 0.0;
                for (int i = 0; i < m; i++) d += Wk[q][i] * Nb[i][j];
                err_n = fmax(err_n, fabs(d));
            }
        }
        double e_all = fmax(err_n, err_t / (1.0 + wmax));
        if (r > 0) {
            double pmax = 0.0, tmax = 0.0;
            for (int i = 0; i < m; i++) tmax = fmax(tmax, fabs(tp[i]));
            for (int j = 0; j < r; j++) {
                double d = 0.0;
                for (int i = 0; i < m; i++) d += Nb[i][j] * tp[i];
                pmax = fmax(pmax, fabs(d));
            }
            e_all = fmax(e_all, pmax / (1.0 + tmax));
            if (!(big < 1e8)) e_all = INFINITY;
        }
        if (e_all != e_all) e_all = INFINITY;
        err[k] = e_all;
        for (int i = 0; i < m; i++) {
            tout[i] = tp[i];
            for (int j = 0; j < r; j++) nout[i * r + j] = Nb[i][j];
        }
    }
    return 0;
}
"""

CFLAGS = ("-O2",)

_LOCK = threading.Lock()
_STATE: dict[str, object] = {}


def load():
    """The compiled ``cdpr_tda`` (ctypes function), or None without a compiler or when
    the build fails (then :meth:`cdpr_ws.model.Model.tda` keeps the CasADi path)."""
    from .model import compile_c_source  # here: the model imports this module

    with _LOCK:
        if "fun" not in _STATE:
            fun = None
            try:
                path = compile_c_source(SOURCE, "tda", CFLAGS)
                if path is not None:
                    fun = ctypes.CDLL(str(path)).cdpr_tda
                    i, d, p = ctypes.c_int, ctypes.c_double, ctypes.c_void_p
                    fun.argtypes = [i, ctypes.c_long, p, p, p, p, d, d, p, p, p, p, p, p]
                    fun.restype = ctypes.c_int
            except (OSError, AttributeError):
                fun = None
            _STATE["fun"] = fun
        return _STATE["fun"]


def _ptr(arr: np.ndarray | None) -> int | None:
    """The address of a C-contiguous float64 array's data (None for None)."""
    return None if arr is None else arr.ctypes.data


class Tda:
    """The kernel bound to one robot (no pulleys, 6 <= m <= 16): its geometry converted
    once, so a call costs the poses' work and little else."""

    def __init__(self, fun, robot) -> None:
        self.fun = fun
        self.m = int(robot.m)
        self._keep = [
            np.ascontiguousarray(robot.a, dtype=float),
            np.ascontiguousarray(robot.b, dtype=float),
            np.ascontiguousarray(robot.com, dtype=float),
        ]
        self._geometry = [_ptr(v) for v in self._keep]
        self.mass, self.gravity = float(robot.mass), float(robot.gravity)

    def __call__(self, x: np.ndarray, w_ext: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """(W (N, 6, m), w (N, 6), tau_p (N, m), N (N, m, m - 6), err (N,)) at poses
        ``x`` (N, 6) [m, rad], under gravity (``w_ext`` None) or the total wrenches
        ``w_ext`` (N, 6) [N, N m]."""
        m = self.m
        n = x.shape[0]
        x = np.ascontiguousarray(x, dtype=float)
        wx = None if w_ext is None else np.ascontiguousarray(w_ext, dtype=float)
        W = np.empty((n, 6, m))
        w = np.empty((n, 6))
        tau_p = np.empty((n, m))
        nb = np.empty((n, m, m - 6))
        err = np.empty(n)
        self.fun(
            m,
            n,
            _ptr(x),
            *self._geometry,
            self.mass,
            self.gravity,
            _ptr(wx),
            _ptr(W),
            _ptr(w),
            _ptr(tau_p),
            _ptr(nb),
            _ptr(err),
        )
        return W, w, tau_p, nb, err
