"""The redundancy-2 polygon closed forms of :mod:`cdpr_ws.feasibility` in compiled C.

:func:`cdpr_ws.feasibility.polygon_margins` evaluates the closed forms (the module
docstring of :mod:`cdpr_ws.feasibility` has the math) either as numpy passes over
(m, P, chunk) temporaries (``_kernel_r2``, the reference and the fallback) or, by default,
through the C function below: the same operations in the same order (the margins are
bitwise equal, tested in tests/test_polygon_kernel.py), on blocks of 4 poses, one SIMD
lane each (explicit vectors: every operation is one vector instruction over the block),
whose working set stays in the L1/L2 cache, instead of some 30 numpy passes over arrays
of several hundred KB. It is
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

#define B 4 /* poses per block: one vector of B doubles per quantity (SIMD lanes) */
#define MAXM 16
#define MAXP ((MAXM - 1) * (MAXM - 2) / 2)

/* B doubles, and B 64-bit lane masks (-1 true, 0 false), by GCC's vector extensions
   (also in clang): each operation is the same IEEE operation in every lane, lowered to
   the target's SIMD registers (one AVX2 register, or two SSE2 ones, per vector). B = 4
   keeps the loop's live vectors in the 16 registers; B = 8 spilled them (5x slower).
   Written with explicit vectors because GCC does not if-convert the scalar loop with
   its NaN rules (it stays scalar and branchy, and data-dependent in speed). */
typedef double vd __attribute__((vector_size(8 * B)));
typedef long vm __attribute__((vector_size(8 * B)));

#define VF static inline __attribute__((always_inline)) vd /* an inlined helper */

/* c ? a : b, lane by lane */
VF sel(vm c, vd a, vd b) { return (vd)((c & (vm)a) | (~c & (vm)b)); }
/* np.minimum / np.maximum: NaN in either argument gives NaN (a's first) */
VF nmin(vd a, vd b) { return sel(a != a, a, sel(b != b, b, sel(a < b, a, b))); }
VF nmax(vd a, vd b) { return sel(a != a, a, sel(b != b, b, sel(a > b, a, b))); }
/* np.fmin / np.fmax (C99 fmin, fmax): NaN is skipped unless both are NaN */
VF fmin_(vd a, vd b) { return sel((b < a) | (a != a), b, a); }
VF fmax_(vd a, vd b) { return sel((b > a) | (a != a), b, a); }
/* np.maximum(g, 0.0) */
VF pos(vd g) { return sel((g > 0.0) | (g != g), g, (vd){0.0}); }
/* fabs: the sign bit cleared */
VF vabs(vd g) { return (vd)((vm)g & 0x7fffffffffffffffL); }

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
        hmin = hmin != hmin ? hmin : (h[i] != h[i] ? h[i] : (hmin < h[i] ? hmin : h[i]));
    }
    for (int k = 0; k < m; k++) {
        double v = INFINITY;
        for (int i = 0; i < m; i++)
            if (i != k) v = v != v ? v : (h[i] != h[i] ? h[i] : (v < h[i] ? v : h[i]));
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
    const vd zero = {0.0}, nan = zero + NAN, deg = zero + degenerate;
    vd n0[MAXM], n1[MAXM], cross[MAXM * MAXM];
    vd d_lo[MAXM], d_hi[MAXM], tk[MAXM];
    vd up_s[MAXP], dn_s[MAXP], gk_s[MAXP], d_s[MAXP];
    vd vr[MAXM], vl[MAXM], line[MAXM];
    for (long p0 = 0; p0 < n; p0 += B) {
        const int nl = n - p0 < B ? (int)(n - p0) : B;
        for (int a = 0; a < m; a++)
            for (int l = 0; l < B; l++) {
                const long p = p0 + (l < nl ? l : nl - 1); /* pad with a real pose */
                n0[a][l] = nb[((size_t)p * m + a) * 2];
                n1[a][l] = nb[((size_t)p * m + a) * 2 + 1];
            }
        for (int a = 0; a < m; a++)
            for (int b = 0; b < m; b++) {
                vd c = n0[a] * n1[b];
                c -= n1[a] * n0[b];
                cross[a * m + b] = c;
            }
        for (int v = 0; v < nv; v++) {
            for (int i = 0; i < m; i++) {
                for (int l = 0; l < B; l++) {
                    const long p = p0 + (l < nl ? l : nl - 1);
                    tk[i][l] = tau_p[((size_t)v * n + p) * m + i];
                }
                d_lo[i] = tk[i] - lo[i];
                d_hi[i] = hi[i] - tk[i];
            }
            vd fs = nan;
            for (int k = 0; k < m; k++) {
                vd fr = nan, fl = nan;
                for (int s = 0; s < P; s++) {
                    const int q = k * P + s, i = pi[q], j = pj[q];
                    const vd gk = cross[i * m + j], gi = cross[j * m + k],
                             gj = cross[k * m + i];
                    const vd gp_i = pos(gi), gn_i = gp_i - gi;
                    const vd gp_j = pos(gj), gn_j = gp_j - gj;
                    vd d = gp_i + gn_i;
                    d += gp_j;
                    d += gn_j;
                    vd up = gp_i * d_lo[i];
                    up += gn_i * d_hi[i];
                    up += gp_j * d_lo[j];
                    up += gn_j * d_hi[j];
                    vd dn = gp_i * d_hi[i];
                    dn += gn_i * d_lo[i];
                    dn += gp_j * d_hi[j];
                    dn += gn_j * d_lo[j];
                    if (line_test) {
                        up_s[s] = up;
                        dn_s[s] = dn;
                        gk_s[s] = gk;
                        d_s[s] = d;
                    }
                    /* RSFW_k: the line tau_k = 0 */
                    const vd gt = gk * tk[k];
                    vd a = up + gt;
                    a = nmin(a, dn - gt);
                    fr = fmin_(fr, sel(d < deg, nan, a / d));
                    if (release_map) {
                        vd val = sel(gk > 0.0, dn, up);
                        const vd ag = vabs(gk);
                        val /= sel(ag < deg, nan, ag);
                        fl = fmax_(fl, -val);
                    }
                    if (j < k) { /* the unordered triple i < j < k, once */
                        const vd gkp = pos(gk), gkn = gkp - gk;
                        vd den = gkp + gkn;
                        den += d;
                        vd u = gkp * d_lo[k];
                        u += gkn * d_hi[k];
                        u += up;
                        vd w = gkp * d_hi[k];
                        w += gkn * d_lo[k];
                        w += dn;
                        fs = fmin_(fs, sel(den < deg, nan, nmin(u, w) / den));
                    }
                }
                vr[k] = nmin(fr, zero + others_h[k]);
                if (!release_map) continue;
                vl[k] = nmax(fl + tk[k], zero);
                if (line_test) {
                    fr = nan;
                    for (int s = 0; s < P; s++) {
                        const vd dl = sel(d_s[s] < deg, nan, d_s[s]);
                        const vd gt = gk_s[s] * (tk[k] - vl[k]);
                        vd a = up_s[s] + gt;
                        a = nmin(a, dn_s[s] - gt);
                        fr = fmin_(fr, a / dl);
                    }
                    line[k] = nmin(fr, zero + others_h[k]);
                }
            }
            const vd vs = nmin(fs, zero + hmin);
            if (release_map)
                for (int k = 0; k < m; k++) {
                    const vm released = vr[k] >= -tol;
                    vm valid;
                    if (line_test) {
                        valid = (line[k] >= -tol) & (vl[k] <= hi[k] + tol);
                        valid |= vs >= -tol;
                    } else {
                        valid = vs >= -tol;
                    }
                    valid |= released;
                    const vd lk = sel(released, zero, vl[k]);
                    vl[k] = sel(valid, lk, nan);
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
                    for (int k = 0; k < m; k++) {
                        const double a = rsfw[p * m + k], b = vr[k][l];
                        rsfw[p * m + k] = a != a ? a : (b != b ? b : (a < b ? a : b));
                        if (release_map) {
                            const double c = low[p * m + k], e = vl[k][l];
                            low[p * m + k] = c != c ? c : (e != e ? e : (c > e ? c : e));
                        }
                    }
                    const double a = sfw[p], b = vs[l];
                    sfw[p] = a != a ? a : (b != b ? b : (a < b ? a : b));
                }
            }
        }
    }
    return 0;
}
"""

CFLAGS = ("-O3", "-fno-trapping-math", "-ffp-contract=off", "-Wno-psabi")
"""Added to the default flags: the block's vectors are SSE2 registers, and AVX2 ones in
the ``target_clones`` copy chosen at load time on CPUs that have it. No -ffast-math and
no contraction into FMA (``-ffp-contract=off``, whatever the target offers): every
operation is rounded as in numpy. (``-Wno-psabi``: GCC's note on passing vectors to the
inlined helpers.)"""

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
