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
  inf when |W_a^-1 W_b| >= 1e8 or a pivot is below 1e-10 of W_a's largest entry (a
  rank-deficient W_a, whose consistent system would else give a finite solution that
  lost a dimension of ker W): the caller redoes those poses by QR.

The results agree with the CasADi path to rounding (``tests/test_statics_kernel.py``:
1e-12 relative on W, tau_p and N, on CRAFT, on a rotated and offset robot, and on a
6-cable one). The source is compiled and cached like the polygon kernel
(:func:`cdpr_ws.model.compile_c_source`) and called through ctypes, which releases the
GIL. Without a compiler :func:`load` returns None and the CasADi path runs.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["MAX_CABLES", "SOURCE", "Tda", "load"]

MAX_CABLES = 16
"""Largest m the kernel takes (its per-pose arrays are on the stack)."""

SOURCE = r"""
#include <math.h>
#include <string.h>

#define MAXM 16
#define PIV_TOL 1e-10 /* relative pivot below which W_a is singular */
#define B 4 /* poses per block: the innermost loops run over them (SIMD lanes) */

/* B poses at a time, pose k of the block in lane l = k % B; everything as in the
   scalar formulas of the module docstring. x (n, 6); a, b (m, 3); com (3); w_ext (n, 6)
   or NULL (gravity). Outputs: W (n, 6, m), w (n, 6), tau_p (n, m), nb (n, m, m - 6),
   err (n). Returns 0, or -1 when m is out of range. */
#if defined(__x86_64__) && defined(__linux__) && defined(__GNUC__)
__attribute__((target_clones("avx2", "default")))
#endif
int cdpr_tda(int m, long n, const double *x, const double *a, const double *b,
             const double *com, double mass, double gravity, const double *w_ext,
             double *W, double *w, double *tau_p, double *nb, double *err) {
    if (m < 6 || m > MAXM) return -1;
    const int r = m - 6;
    for (long k0 = 0; k0 < n; k0 += B) {
        int nl = n - k0 < B ? (int)(n - k0) : B;
        double R[3][3][B], p[3][B], Wk[6][MAXM][B], wk[6][B];
        for (int l = 0; l < B; l++) {
            const double *xk = x + 6 * (k0 + (l < nl ? l : 0)); /* pad with lane 0 */
            double cr = cos(xk[3]), sr = sin(xk[3]);
            double cp = cos(xk[4]), sp = sin(xk[4]);
            double cy = cos(xk[5]), sy = sin(xk[5]);
            R[0][0][l] = cy * cp; R[0][1][l] = cy * sp * sr - sy * cr;
            R[0][2][l] = cy * sp * cr + sy * sr;
            R[1][0][l] = sy * cp; R[1][1][l] = sy * sp * sr + cy * cr;
            R[1][2][l] = sy * sp * cr - cy * sr;
            R[2][0][l] = -sp; R[2][1][l] = cp * sr; R[2][2][l] = cp * cr;
            for (int q = 0; q < 3; q++) p[q][l] = xk[q];
        }
        for (int i = 0; i < m; i++) {
            const double *bi = b + 3 * i, *ai = a + 3 * i;
            for (int l = 0; l < B; l++) {
                double rb0 = R[0][0][l] * bi[0] + R[0][1][l] * bi[1] + R[0][2][l] * bi[2];
                double rb1 = R[1][0][l] * bi[0] + R[1][1][l] * bi[1] + R[1][2][l] * bi[2];
                double rb2 = R[2][0][l] * bi[0] + R[2][1][l] * bi[1] + R[2][2][l] * bi[2];
                double l0 = ai[0] - p[0][l] - rb0, l1 = ai[1] - p[1][l] - rb1;
                double l2 = ai[2] - p[2][l] - rb2;
                double len = sqrt(l0 * l0 + l1 * l1 + l2 * l2);
                double u0 = l0 / len, u1 = l1 / len, u2 = l2 / len;
                Wk[0][i][l] = u0;
                Wk[1][i][l] = u1;
                Wk[2][i][l] = u2;
                Wk[3][i][l] = rb1 * u2 - rb2 * u1;
                Wk[4][i][l] = rb2 * u0 - rb0 * u2;
                Wk[5][i][l] = rb0 * u1 - rb1 * u0;
            }
        }
        for (int l = 0; l < B; l++) {
            long k = k0 + (l < nl ? l : 0);
            if (w_ext) {
                for (int q = 0; q < 6; q++) wk[q][l] = w_ext[6 * k + q];
            } else {
                double f = -mass * gravity;
                double rc0 = R[0][0][l] * com[0] + R[0][1][l] * com[1] + R[0][2][l] * com[2];
                double rc1 = R[1][0][l] * com[0] + R[1][1][l] * com[1] + R[1][2][l] * com[2];
                wk[0][l] = 0.0;
                wk[1][l] = 0.0;
                wk[2][l] = f;
                wk[3][l] = rc1 * f; /* rc x (0, 0, f) */
                wk[4][l] = -rc0 * f;
                wk[5][l] = 0.0;
            }
        }
        /* [W_a | W_b, -w] reduced by partial pivoting, lane by lane for the row swaps */
        double A[6][6][B], S[6][MAXM - 5][B];
        int singular[B];
        for (int q = 0; q < 6; q++) {
            for (int c = 0; c < 6; c++)
                for (int l = 0; l < B; l++) A[q][c][l] = Wk[q][c][l];
            for (int j = 0; j < r; j++)
                for (int l = 0; l < B; l++) S[q][j][l] = Wk[q][6 + j][l];
            for (int l = 0; l < B; l++) S[q][r][l] = -wk[q][l];
        }
        /* a pivot below PIV_TOL of W_a's largest entry is a rank loss: a consistent
           rank-deficient system (every W_a of a robot whose W has rank < 6) would else
           give a finite solution of a lost dimension's round-off with a tiny err */
        double scale[B];
        for (int l = 0; l < B; l++) {
            singular[l] = 0;
            scale[l] = 0.0;
            for (int q = 0; q < 6; q++)
                for (int c = 0; c < 6; c++) scale[l] = fmax(scale[l], fabs(A[q][c][l]));
        }
        for (int c = 0; c < 6; c++) {
            for (int l = 0; l < B; l++) {
                int piv = c;
                double best = fabs(A[c][c][l]);
                for (int q = c + 1; q < 6; q++)
                    if (fabs(A[q][c][l]) > best) { best = fabs(A[q][c][l]); piv = q; }
                if (!(best > PIV_TOL * scale[l])) { singular[l] = 1; A[c][c][l] = 1.0; continue; }
                if (piv != c) {
                    for (int t = 0; t < 6; t++) {
                        double v = A[c][t][l]; A[c][t][l] = A[piv][t][l]; A[piv][t][l] = v;
                    }
                    for (int t = 0; t <= r; t++) {
                        double v = S[c][t][l]; S[c][t][l] = S[piv][t][l]; S[piv][t][l] = v;
                    }
                }
            }
            double inv[B];
            for (int l = 0; l < B; l++) inv[l] = 1.0 / A[c][c][l];
            for (int q = c + 1; q < 6; q++) {
                double f[B];
                for (int l = 0; l < B; l++) f[l] = A[q][c][l] * inv[l];
                for (int t = c; t < 6; t++)
                    for (int l = 0; l < B; l++) A[q][t][l] -= f[l] * A[c][t][l];
                for (int t = 0; t <= r; t++)
                    for (int l = 0; l < B; l++) S[q][t][l] -= f[l] * S[c][t][l];
            }
        }
        for (int c = 5; c >= 0; c--)
            for (int t = 0; t <= r; t++)
                for (int l = 0; l < B; l++) {
                    double v = S[c][t][l];
                    for (int q = c + 1; q < 6; q++) v -= A[c][q][l] * S[q][t][l];
                    S[c][t][l] = v / A[c][c][l];
                }
        /* N by Gram-Schmidt on [-sol_j; e_j]; tau_p = tau0 - N N^T tau0 */
        double Nb[MAXM][MAXM - 6 + 1][B], big[B], tp[MAXM][B];
        for (int l = 0; l < B; l++) big[l] = 0.0;
        for (int j = 0; j < r; j++) {
            double e[MAXM][B];
            for (int q = 0; q < 6; q++)
                for (int l = 0; l < B; l++) {
                    double v = fabs(S[q][j][l]);
                    big[l] = v <= big[l] ? big[l] : v; /* NaN stays: err is then inf */
                    e[q][l] = -S[q][j][l];
                }
            for (int q = 0; q < r; q++)
                for (int l = 0; l < B; l++) e[6 + q][l] = q == j ? 1.0 : 0.0;
            for (int pp = 0; pp < j; pp++) {
                double d[B] = {0};
                for (int i = 0; i < m; i++)
                    for (int l = 0; l < B; l++) d[l] += Nb[i][pp][l] * e[i][l];
                for (int i = 0; i < m; i++)
                    for (int l = 0; l < B; l++) e[i][l] -= d[l] * Nb[i][pp][l];
            }
            double nn[B] = {0};
            for (int i = 0; i < m; i++)
                for (int l = 0; l < B; l++) nn[l] += e[i][l] * e[i][l];
            for (int l = 0; l < B; l++) nn[l] = 1.0 / sqrt(nn[l]);
            for (int i = 0; i < m; i++)
                for (int l = 0; l < B; l++) Nb[i][j][l] = e[i][l] * nn[l];
        }
        for (int i = 0; i < m; i++)
            for (int l = 0; l < B; l++) tp[i][l] = i < 6 ? S[i][r][l] : 0.0;
        for (int j = 0; j < r; j++) {
            double d[B] = {0};
            for (int i = 0; i < 6; i++)
                for (int l = 0; l < B; l++) d[l] += Nb[i][j][l] * S[i][r][l];
            for (int i = 0; i < m; i++)
                for (int l = 0; l < B; l++) tp[i][l] -= Nb[i][j][l] * d[l];
        }
        double err_n[B] = {0}, err_t[B] = {0}, wmax[B] = {0};
        for (int q = 0; q < 6; q++) {
            double s[B];
            for (int l = 0; l < B; l++) s[l] = wk[q][l];
            for (int i = 0; i < m; i++)
                for (int l = 0; l < B; l++) s[l] += Wk[q][i][l] * tp[i][l];
            for (int l = 0; l < B; l++) {
                err_t[l] = fmax(err_t[l], fabs(s[l]));
                wmax[l] = fmax(wmax[l], fabs(wk[q][l]));
            }
            for (int j = 0; j < r; j++) {
                double d[B] = {0};
                for (int i = 0; i < m; i++)
                    for (int l = 0; l < B; l++) d[l] += Wk[q][i][l] * Nb[i][j][l];
                for (int l = 0; l < B; l++) err_n[l] = fmax(err_n[l], fabs(d[l]));
            }
        }
        double e_all[B];
        for (int l = 0; l < B; l++) e_all[l] = fmax(err_n[l], err_t[l] / (1.0 + wmax[l]));
        if (r > 0) {
            double pmax[B] = {0}, tmax[B] = {0};
            for (int i = 0; i < m; i++)
                for (int l = 0; l < B; l++) tmax[l] = fmax(tmax[l], fabs(tp[i][l]));
            for (int j = 0; j < r; j++) {
                double d[B] = {0};
                for (int i = 0; i < m; i++)
                    for (int l = 0; l < B; l++) d[l] += Nb[i][j][l] * tp[i][l];
                for (int l = 0; l < B; l++) pmax[l] = fmax(pmax[l], fabs(d[l]));
            }
            for (int l = 0; l < B; l++) {
                e_all[l] = fmax(e_all[l], pmax[l] / (1.0 + tmax[l]));
                if (!(big[l] < 1e8)) e_all[l] = INFINITY;
            }
        }
        for (int l = 0; l < nl; l++) {
            long k = k0 + l;
            double *Wout = W + 6 * m * k, *tout = tau_p + m * k, *nout = nb + m * r * k;
            for (int q = 0; q < 6; q++) {
                w[6 * k + q] = wk[q][l];
                for (int i = 0; i < m; i++) Wout[q * m + i] = Wk[q][i][l];
            }
            double e = e_all[l];
            if (singular[l] || e != e) e = INFINITY;
            err[k] = e;
            for (int i = 0; i < m; i++) {
                tout[i] = singular[l] ? NAN : tp[i][l];
                for (int j = 0; j < r; j++) nout[i * r + j] = singular[l] ? NAN : Nb[i][j][l];
            }
        }
    }
    return 0;
}
"""

CFLAGS = ("-O3", "-fno-trapping-math")

_LOCK = threading.Lock()
_STATE: dict[str, object] = {}


def load(compile_c_source: Callable[..., Path | None]):
    """The compiled ``cdpr_tda`` (ctypes function), or None without a compiler or when
    the build fails (then :meth:`cdpr_ws.model.Model.tda` keeps the CasADi path).

    ``compile_c_source`` is :func:`cdpr_ws.model.compile_c_source` (passed in by the
    model, which imports this module: so this module imports no other of cdpr_ws)."""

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
