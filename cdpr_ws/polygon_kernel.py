"""The redundancy-2 polygon closed forms of :mod:`cdpr_ws.feasibility` in compiled C.

:func:`cdpr_ws.feasibility.polygon_margins` evaluates the closed forms (the module
docstring of :mod:`cdpr_ws.feasibility` has the math) either as numpy passes over
(m, P, chunk) temporaries (``_kernel_r2``, the reference and the fallback) or, by default,
through the C function below: the same operations in the same order (the margins are
bitwise equal on CRAFT's grids), on blocks of 8 poses whose working set (about 50 KB)
stays in the L1/L2 cache, with the innermost loops over the block's poses vectorised
(SIMD lanes), instead of some 30 numpy passes over arrays of several hundred KB. It is
written by hand rather than generated from CasADi: loops over the C(m - 1, 2) pairs
compile in a second where the unrolled SX graph of 168 triples is tens of thousands of
statements, and the NaN rules below are explicit.

NaN rules, as numpy's: ``np.fmin.reduce`` (skips NaN) over the triples and pairs
(``fmin_``, ``fmax_``), and ``np.minimum``/``np.maximum`` (propagate NaN) everywhere
else (``nmin``, ``nmax``). Every slack is a sum of non-negative-weighted distances to
the bounds, so it is exact at any scale of the bounds, as in numpy.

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

from .errors import InputError
from .model import CodegenWarning, compile_c_source

__all__ = ["MAX_CABLES", "SOURCE", "load", "polygon_r2"]

MAX_CABLES = 16
"""Largest m the C kernel takes (its per-block arrays are on the stack); MAXM in C."""

SOURCE = r"""
#include <math.h>
#include <stddef.h>

/* np.minimum / np.maximum: NaN in either argument gives NaN */
static inline double nmin(double a, double b) {
    return a != a ? a : (b != b ? b : (a < b ? a : b));
}
static inline double nmax(double a, double b) {
    return a != a ? a : (b != b ? b : (a > b ? a : b));
}
/* np.fmin / np.fmax (C99 fmin, fmax, inlined): NaN is skipped unless both are NaN */
static inline double fmin_(double a, double b) { return (b < a || a != a) ? b : a; }
static inline double fmax_(double a, double b) { return (b > a || a != a) ? b : a; }
/* np.maximum(g, 0.0) */
static inline double pos(double g) { return g != g ? g : (g > 0.0 ? g : 0.0); }

#define B 8 /* poses per block: the innermost loops run over them (SIMD lanes) */
#define MAXM 16
#define MAXP ((MAXM - 1) * (MAXM - 2) / 2)

/* The closed forms of cdpr_ws.feasibility._kernel_r2 / _vertex_r2 at n poses, the same
   operations in the same order. tau_p (nv, n, m), nb (n, m, 2), lo, hi (m,) [N]; out:
   sfw (n,), rsfw (n, m), low (n, m) (written only when release_map). line_test: some
   t_min > 0. Returns 0, or -1 when m is out of range. */
#if defined(__x86_64__) && defined(__linux__) && defined(__GNUC__)
/* an AVX2 copy chosen at load time (ifunc: ELF/glibc only); elsewhere the default */
__attribute__((target_clones("avx2", "default")))
#endif
int cdpr_polygon_r2(int m, long n, int nv, const double *tau_p, const double *nb,
                    const double *lo, const double *hi, double tol, double degenerate,
                    int release_map, int line_test, double *sfw, double *rsfw,
                    double *low) {
    if (m < 3 || m > MAXM) return -1;
    const int P = (m - 1) * (m - 2) / 2;
    double h[MAXM], others_h[MAXM];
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
    /* for cable k, its P pairs (i, j) of the other cables, i < j */
    int pi[MAXM * MAXP], pj[MAXM * MAXP];
    for (int k = 0, q = 0; k < m; k++)
        for (int i = 0; i < m; i++)
            for (int j = i + 1; j < m; j++)
                if (i != k && j != k) {
                    pi[q] = i;
                    pj[q] = j;
                    q++;
                }
    double n0[MAXM][B], n1[MAXM][B], cross[MAXM * MAXM][B];
    double d_lo[MAXM][B], d_hi[MAXM][B], tk[MAXM][B];
    double up_s[MAXP][B], dn_s[MAXP][B], gk_s[MAXP][B], d_s[MAXP][B];
    double vs[B], fs[B], fr[B], fl[B], vr[MAXM][B], vl[MAXM][B], line[MAXM][B];
    for (long p0 = 0; p0 < n; p0 += B) {
        const int nl = n - p0 < B ? (int)(n - p0) : B;
        for (int a = 0; a < m; a++)
            for (int l = 0; l < B; l++) {
                const long p = p0 + (l < nl ? l : nl - 1); /* pad with a real pose */
                n0[a][l] = nb[((size_t)p * m + a) * 2];
                n1[a][l] = nb[((size_t)p * m + a) * 2 + 1];
            }
        for (int a = 0; a < m; a++)
            for (int b = 0; b < m; b++)
                for (int l = 0; l < B; l++) {
                    double c = n0[a][l] * n1[b][l];
                    c -= n1[a][l] * n0[b][l];
                    cross[a * m + b][l] = c;
                }
        for (int v = 0; v < nv; v++) {
            for (int i = 0; i < m; i++)
                for (int l = 0; l < B; l++) {
                    const long p = p0 + (l < nl ? l : nl - 1);
                    const double t = tau_p[((size_t)v * n + p) * m + i];
                    tk[i][l] = t;
                    d_lo[i][l] = t - lo[i];
                    d_hi[i][l] = hi[i] - t;
                }
            for (int l = 0; l < B; l++) fs[l] = NAN;
            for (int k = 0; k < m; k++) {
                for (int l = 0; l < B; l++) {
                    fr[l] = NAN;
                    fl[l] = NAN;
                }
                for (int s = 0; s < P; s++) {
                    const int q = k * P + s, i = pi[q], j = pj[q];
                    for (int l = 0; l < B; l++) {
                        const double gk = cross[i * m + j][l], gi = cross[j * m + k][l],
                                     gj = cross[k * m + i][l];
                        const double gp_i = pos(gi), gn_i = gp_i - gi;
                        const double gp_j = pos(gj), gn_j = gp_j - gj;
                        double d = gp_i + gn_i;
                        d += gp_j;
                        d += gn_j;
                        double up = gp_i * d_lo[i][l];
                        up += gn_i * d_hi[i][l];
                        up += gp_j * d_lo[j][l];
                        up += gn_j * d_hi[j][l];
                        double dn = gp_i * d_hi[i][l];
                        dn += gn_i * d_lo[i][l];
                        dn += gp_j * d_hi[j][l];
                        dn += gn_j * d_lo[j][l];
                        up_s[s][l] = up;
                        dn_s[s][l] = dn;
                        gk_s[s][l] = gk;
                        d_s[s][l] = d;
                        /* RSFW_k: the line tau_k = 0 */
                        const double gt = gk * tk[k][l];
                        double a = up + gt;
                        a = nmin(a, dn - gt);
                        fr[l] = fmin_(fr[l], d < degenerate ? NAN : a / d);
                    }
                    if (release_map)
                        for (int l = 0; l < B; l++) {
                            const double gk = gk_s[s][l];
                            double val = gk > 0.0 ? dn_s[s][l] : up_s[s][l];
                            const double ag = fabs(gk);
                            val /= ag < degenerate ? NAN : ag;
                            fl[l] = fmax_(fl[l], -val);
                        }
                    if (j < k) /* the unordered triple i < j < k, once */
                        for (int l = 0; l < B; l++) {
                            const double gk = gk_s[s][l];
                            const double gkp = pos(gk), gkn = gkp - gk;
                            double den = gkp + gkn;
                            den += d_s[s][l];
                            double u = gkp * d_lo[k][l];
                            u += gkn * d_hi[k][l];
                            u += up_s[s][l];
                            double w = gkp * d_hi[k][l];
                            w += gkn * d_lo[k][l];
                            w += dn_s[s][l];
                            fs[l] = fmin_(fs[l], den < degenerate ? NAN : nmin(u, w) / den);
                        }
                }
                for (int l = 0; l < B; l++) vr[k][l] = nmin(fr[l], others_h[k]);
                if (!release_map) continue;
                for (int l = 0; l < B; l++) {
                    double lk = fl[l] + tk[k][l];
                    vl[k][l] = nmax(lk, 0.0);
                }
                if (line_test) {
                    for (int l = 0; l < B; l++) fr[l] = NAN;
                    for (int s = 0; s < P; s++)
                        for (int l = 0; l < B; l++) {
                            const double dl = d_s[s][l] < degenerate ? NAN : d_s[s][l];
                            const double gt = gk_s[s][l] * (tk[k][l] - vl[k][l]);
                            double a = up_s[s][l] + gt;
                            a = nmin(a, dn_s[s][l] - gt);
                            fr[l] = fmin_(fr[l], a / dl);
                        }
                    for (int l = 0; l < B; l++) line[k][l] = nmin(fr[l], others_h[k]);
                }
            }
            for (int l = 0; l < B; l++) vs[l] = nmin(fs[l], hmin);
            if (release_map)
                for (int k = 0; k < m; k++)
                    for (int l = 0; l < B; l++) {
                        const int released = vr[k][l] >= -tol;
                        int valid;
                        if (line_test) {
                            valid = (line[k][l] >= -tol) && (vl[k][l] <= hi[k] + tol);
                            valid = valid || (vs[l] >= -tol);
                        } else {
                            valid = vs[l] >= -tol;
                        }
                        valid = valid || released;
                        double lk = released ? 0.0 : vl[k][l];
                        vl[k][l] = valid ? lk : NAN;
                    }
            for (int l = 0; l < nl; l++) {
                const size_t p = p0 + l;
                if (v == 0) {
                    sfw[p] = vs[l];
                    for (int k = 0; k < m; k++) {
                        rsfw[p * m + k] = vr[k][l];
                        if (release_map) low[p * m + k] = vl[k][l];
                    }
                } else {
                    sfw[p] = nmin(sfw[p], vs[l]);
                    for (int k = 0; k < m; k++) {
                        rsfw[p * m + k] = nmin(rsfw[p * m + k], vr[k][l]);
                        if (release_map) low[p * m + k] = nmax(low[p * m + k], vl[k][l]);
                    }
                }
            }
        }
    }
    return 0;
}
"""

CFLAGS = ("-O3", "-fno-trapping-math")
"""Added to the default flags: -O3 vectorises the loops over a block's poses (SSE2, and
AVX2 in the ``target_clones`` copy chosen at load time on CPUs that have it). No
-ffast-math and no FMA (not enabled by ``avx2``): every operation is rounded as in
numpy."""

_LOCK = threading.Lock()
_STATE: dict[str, object] = {}
_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def load() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    """The compiled ``cdpr_polygon_r2`` (built and cached on first use), or None when it
    cannot be compiled (one :class:`cdpr_ws.model.CodegenWarning` per process)."""
    with _LOCK:
        if "fun" not in _STATE:
            path = compile_c_source(SOURCE, "polygon_r2", CFLAGS)
            fun = None
            if path is not None:
                try:
                    fun = ctypes.CDLL(str(path)).cdpr_polygon_r2
                except OSError:
                    fun = None
            if fun is None:
                warnings.warn(
                    "cdpr_ws: the C polygon kernel could not be compiled (no C compiler, "
                    "or the build failed): the numpy closed forms run instead, about 8x "
                    "slower",
                    CodegenWarning,
                    stacklevel=4,
                )
            else:
                i, d, p = ctypes.c_int, ctypes.c_double, _DOUBLE_P
                fun.argtypes = [i, ctypes.c_long, i, p, p, p, p, d, d, i, i, p, p, p]
                fun.restype = ctypes.c_int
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
        status = fun(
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
        if status != 0:
            raise InputError(f"the C polygon kernel takes 3 <= m <= {MAX_CABLES}, got m = {m}")
    return sfw, rsfw, low
