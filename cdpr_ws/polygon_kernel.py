"""The redundancy-2 polygon closed forms of :mod:`cdpr_ws.feasibility` in compiled C.

:func:`cdpr_ws.feasibility.polygon_margins` evaluates the closed forms (the module
docstring of :mod:`cdpr_ws.feasibility` has the math) either as numpy passes over
(m, P, chunk) temporaries (``_kernel_r2``, the reference and the fallback) or, by default,
through the C function below: the same operations in the same order, one pose at a time,
so a pose's 168 oriented triples stay in registers and the L1 cache instead of some 30
numpy passes over arrays of several hundred KB. It is written by hand rather than
generated from CasADi: a loop over the C(m - 1, 2) pairs is a few hundred lines of
machine code where the unrolled SX graph of 168 triples is tens of thousands of
statements (slow to compile), and the NaN rules below need C's ``fmin``/``fmax``.

NaN rules, as numpy's: ``np.fmin.reduce`` (skips NaN) over the triples and pairs, and
``np.minimum``/``np.maximum`` (propagate NaN) everywhere else: ``nmin``/``nmax`` here.
Every slack is a sum of non-negative-weighted distances to the bounds, so it is exact
at any scale of the bounds, as in numpy.

The source is compiled with the system C compiler and cached on disk like the model's
generated code (:func:`cdpr_ws.model.compile_c_source`), and called through ctypes,
which releases the GIL: the workspace's threads run it in parallel. Without a compiler
:func:`load` returns None (with one :class:`cdpr_ws.model.CodegenWarning`) and the numpy
kernel runs.
"""

from __future__ import annotations

import ctypes
import threading
import warnings

import numpy as np

from .model import CodegenWarning, compile_c_source

__all__ = ["MAX_CABLES", "SOURCE", "load", "polygon_r2"]

MAX_CABLES = 16
"""Largest m the C kernel takes (its per-pose arrays are on the stack)."""

SOURCE = r"""
#include <math.h>
#include <stddef.h>

/* np.minimum / np.maximum: NaN in either argument gives NaN */
static inline double nmin(double a, double b) {
    if (a != a) return a;
    if (b != b) return b;
    return a < b ? a : b;
}
static inline double nmax(double a, double b) {
    if (a != a) return a;
    if (b != b) return b;
    return a > b ? a : b;
}
/* np.fmin / np.fmax (C99 fmin, fmax, inlined): NaN is skipped unless both are NaN */
static inline double fmin_(double a, double b) { return (b < a || a != a) ? b : a; }
static inline double fmax_(double a, double b) { return (b > a || a != a) ? b : a; }

/* np.maximum(g, 0.0) */
static inline double pos(double g) { return g != g ? g : (g > 0.0 ? g : 0.0); }

/* The closed forms of cdpr_ws.feasibility._kernel_r2 / _vertex_r2 at n poses.
   tau_p (nv, n, m), nb (n, m, 2), lo, hi (m,) [N]; out: sfw (n,), rsfw (n, m),
   low (n, m) (written only when release_map). line_test: some t_min > 0. */
void cdpr_polygon_r2(int m, long n, int nv, const double *tau_p, const double *nb,
                     const double *lo, const double *hi, double tol, double degenerate,
                     int release_map, int line_test, double *sfw, double *rsfw,
                     double *low) {
    const int P = (m - 1) * (m - 2) / 2;
    double h[m], others_h[m], cross[m * m];
    double hmin = INFINITY;
    for (int i = 0; i < m; i++) {
        h[i] = 0.5 * (hi[i] - lo[i]);
        hmin = nmin(hmin, h[i]);
    }
    for (int k = 0; k < m; k++) {
        double v = INFINITY;
        for (int i = 0; i < m; i++)
            if (i != k) v = nmin(v, h[i]);
        others_h[k] = v;
    }
    /* per (k, pair): the pair (i, j), its cross products and the triple flag */
    int pi[m * P], pj[m * P];
    for (int k = 0, q = 0; k < m; k++)
        for (int i = 0; i < m; i++)
            for (int j = i + 1; j < m; j++)
                if (i != k && j != k) {
                    pi[q] = i;
                    pj[q] = j;
                    q++;
                }
    double g_k[m * P], gp_i[m * P], gn_i[m * P], gp_j[m * P], gn_j[m * P], d_ij[m * P];
    double gkp[m * P], gkn[m * P], den[m * P];
    double up_ij[m * P], dn_ij[m * P];
    double d_lo[m], d_hi[m];
    double vs, vr[m], vl[m];
    for (long p = 0; p < n; p++) {
        const double *np_ = nb + (size_t)p * m * 2;
        for (int a = 0; a < m; a++)
            for (int b = 0; b < m; b++) {
                double c = np_[2 * a] * np_[2 * b + 1];
                c -= np_[2 * a + 1] * np_[2 * b];
                cross[a * m + b] = c;
            }
        for (int k = 0; k < m; k++)
            for (int s = 0; s < P; s++) {
                const int q = k * P + s, i = pi[q], j = pj[q];
                const double gk = cross[i * m + j], gi = cross[j * m + k],
                             gj = cross[k * m + i];
                g_k[q] = gk;
                gp_i[q] = pos(gi);
                gn_i[q] = gp_i[q] - gi;
                gp_j[q] = pos(gj);
                gn_j[q] = gp_j[q] - gj;
                double d = gp_i[q] + gn_i[q];
                d += gp_j[q];
                d += gn_j[q];
                d_ij[q] = d;
                if (j < k) { /* the unordered triple i < j < k */
                    gkp[q] = pos(gk);
                    gkn[q] = gkp[q] - gk;
                    double e = gkp[q] + gkn[q];
                    e += d;
                    den[q] = e;
                }
            }
        for (int v = 0; v < nv; v++) {
            const double *tp = tau_p + ((size_t)v * n + p) * m;
            for (int i = 0; i < m; i++) {
                d_lo[i] = tp[i] - lo[i];
                d_hi[i] = hi[i] - tp[i];
            }
            double fs = NAN;
            for (int q = 0, k = 0, s = 0; q < m * P; q++, s++) {
                if (s == P) {
                    s = 0;
                    k++;
                }
                const int i = pi[q], j = pj[q];
                double up = gp_i[q] * d_lo[i];
                up += gn_i[q] * d_hi[i];
                up += gp_j[q] * d_lo[j];
                up += gn_j[q] * d_hi[j];
                double dn = gp_i[q] * d_hi[i];
                dn += gn_i[q] * d_lo[i];
                dn += gp_j[q] * d_hi[j];
                dn += gn_j[q] * d_lo[j];
                up_ij[q] = up;
                dn_ij[q] = dn;
                if (j < k) {
                    double u = gkp[q] * d_lo[k];
                    u += gkn[q] * d_hi[k];
                    u += up;
                    double w = gkp[q] * d_hi[k];
                    w += gkn[q] * d_lo[k];
                    w += dn;
                    fs = fmin_(fs, nmin(u, w) / den[q]);
                }
            }
            vs = nmin(fs, hmin);
            for (int k = 0; k < m; k++) {
                double fr = NAN, fl = NAN;
                for (int s = 0; s < P; s++) {
                    const int q = k * P + s;
                    const double gt = g_k[q] * tp[k];
                    double a = up_ij[q] + gt;
                    a = nmin(a, dn_ij[q] - gt);
                    fr = fmin_(fr, a / d_ij[q]);
                    if (release_map) {
                        double val = g_k[q] > 0.0 ? dn_ij[q] : up_ij[q];
                        val /= fabs(g_k[q]);
                        fl = fmax_(fl, -val);
                    }
                }
                vr[k] = nmin(fr, others_h[k]);
                if (!release_map) continue;
                double lk = fl + tp[k];
                lk = nmax(lk, 0.0);
                const int released = vr[k] >= -tol;
                int valid;
                if (line_test) {
                    double fq = NAN;
                    for (int s = 0; s < P; s++) {
                        const int q = k * P + s;
                        const double dl = d_ij[q] < degenerate ? NAN : d_ij[q];
                        const double gt = g_k[q] * (tp[k] - lk);
                        double a = up_ij[q] + gt;
                        a = nmin(a, dn_ij[q] - gt);
                        fq = fmin_(fq, a / dl);
                    }
                    const double line = nmin(fq, others_h[k]);
                    valid = (line >= -tol) && (lk <= hi[k] + tol);
                    valid = valid || (vs >= -tol);
                } else {
                    valid = vs >= -tol;
                }
                valid = valid || released;
                if (released) lk = 0.0;
                if (!valid) lk = NAN;
                vl[k] = lk;
            }
            if (v == 0) {
                sfw[p] = vs;
                for (int k = 0; k < m; k++) {
                    rsfw[(size_t)p * m + k] = vr[k];
                    if (release_map) low[(size_t)p * m + k] = vl[k];
                }
            } else {
                sfw[p] = nmin(sfw[p], vs);
                for (int k = 0; k < m; k++) {
                    rsfw[(size_t)p * m + k] = nmin(rsfw[(size_t)p * m + k], vr[k]);
                    if (release_map)
                        low[(size_t)p * m + k] = nmax(low[(size_t)p * m + k], vl[k]);
                }
            }
        }
    }
}
"""

_LOCK = threading.Lock()
_STATE: dict[str, object] = {}
_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def load() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    """The compiled ``cdpr_polygon_r2`` (built and cached on first use), or None when it
    cannot be compiled (one :class:`cdpr_ws.model.CodegenWarning` per process)."""
    with _LOCK:
        if "fun" not in _STATE:
            path = compile_c_source(SOURCE, "polygon_r2")
            fun = None
            if path is not None:
                try:
                    fun = ctypes.CDLL(str(path)).cdpr_polygon_r2
                except OSError:
                    fun = None
            if fun is None:
                warnings.warn(
                    "cdpr_ws: the C polygon kernel could not be compiled (no C compiler, "
                    "or the build failed): the numpy closed forms run instead, about 3x "
                    "slower",
                    CodegenWarning,
                    stacklevel=4,
                )
            else:
                i, d, p = ctypes.c_int, ctypes.c_double, _DOUBLE_P
                fun.argtypes = [i, ctypes.c_long, i, p, p, p, p, d, d, i, i, p, p, p]
                fun.restype = None
            _STATE["fun"] = fun
        return _STATE["fun"]  # type: ignore[return-value]


def _ptr(a: np.ndarray | None):
    return None if a is None else a.ctypes.data_as(_DOUBLE_P)


def polygon_r2(
    fun,
    tau_p: np.ndarray,
    nb: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    degenerate: float,
    release_map: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Call the compiled kernel ``fun`` on tau_p (V, N, m) [N] and nb (N, m, 2), with
    bounds lo, hi (m,) [N] already checked (t_max capped); returns (sfw (N,), rsfw
    (N, m), min_tension (N, m) or None) [N] as ``polygon_margins``."""
    tau_p = np.ascontiguousarray(tau_p, dtype=float)
    nb = np.ascontiguousarray(nb, dtype=float)
    lo = np.ascontiguousarray(lo, dtype=float)
    hi = np.ascontiguousarray(hi, dtype=float)
    nv, n, m = tau_p.shape
    sfw = np.empty(n)
    rsfw = np.empty((n, m))
    low = np.empty((n, m)) if release_map else None
    if n:
        fun(
            m,
            n,
            nv,
            _ptr(tau_p),
            _ptr(nb),
            _ptr(lo),
            _ptr(hi),
            float(tol),
            float(degenerate),
            int(release_map),
            int(bool(np.any(lo > 0))),
            _ptr(sfw),
            _ptr(rsfw),
            _ptr(low),
        )
    return sfw, rsfw, low
