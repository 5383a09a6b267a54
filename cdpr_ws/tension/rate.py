"""Tension sequences a tension loop can follow: rate limits on a sampled plan.

The minimum-|tau|^2 tensions of each sample (paper Eq. 19) can jump between two samples
of a plan: where the released cable's bound reaches the smallest tension the pose
allows, the feasibility polygon shrinks to a vertex and every other cable is pushed
there within one period (up to 46 N in 1 ms on CRAFT's retreats). No tension loop
follows that. :func:`limit_tension_rate` keeps the per-sample optimum wherever the step
into a sample is within ``tau_rate * dt`` and, around each sample where it is not,
re-solves a window of samples as one convex QP:

    minimise   sum_j |lam_j|^2            (= sum_j |tau_j|^2 - const: tau_p is normal to N)
    subject to t_min,j <= tau_p,j + N_j lam_j <= t_max,j            every sample j
               |tau_j - tau_{j-1}| <= tau_rate (t_j - t_{j-1})      every cable, every step

with the samples on both sides of the window held at their per-sample optimum (and
sample 0, the tensions at the flag, held too). The window starts at a half-width that a
step of the jump's size needs at the limit rate, and doubles until the QP is feasible,
up to ``MAX_HALF_WIDTH`` samples each side. Where no window has a rate-limited
solution, the per-sample optimum is kept and the first sample whose step is too large
is reported: the plan cannot keep the rate there. That happens where the feasible set
is a sliver of zero width (the released cable's bound on the smallest tension the pose
allows, with that minimum taken along a whole edge of the polygon): the optimum runs
from one end of the edge to the other within a period, and no path stays inside.

With ``monotone=k`` (the released cable of a plan, issue 22 §3) the QP also keeps
tau_k non-increasing, tau_k,j <= tau_k,j-1 for every step of the window and the steps in
from and out to the held samples, and a rise of tau_k by more than ``MONO_TOL`` opens a
window as a too-large step does. A window whose QP cannot keep both is reported the
same way (``violation``).

The QP goes straight to Clarabel (the reference solver of :mod:`cdpr_ws.tension.qp`)
in sparse form: a window of w samples has 2w unknowns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import clarabel
import numpy as np
from scipy import sparse

from ..errors import InputError
from .qp import CLARABEL_SETTINGS

__all__ = [
    "MONO_TOL",
    "RATE_TOL",
    "TAU_RATE",
    "RateLimitResult",
    "limit_tension_rate",
    "step_excess",
    "tau_k_rises",
]

TAU_RATE = 2000.0
"""Default largest tension rate of any cable in a plan [N/s]: 2 N per 1 ms period, what
a winch's tension loop follows (a 10 kg platform's 80 N range in 40 ms)."""

MAX_HALF_WIDTH = 64
"""Largest half-width of a re-solved window [samples]: 64 ms at 1 kHz, time for a 128 N
change at 2 N per period, more than the 80 N range of CRAFT's cables (and a bound on
the QP's size: 256 unknowns)."""

RATE_TOL = 1e-6
"""A step may exceed ``tau_rate * dt`` by this much [N] (the QP solver's accuracy)."""

MONO_TOL = 1e-6
"""A non-increasing tau_k may rise by this much in one step [N] (the QP solver's accuracy
and the schedule's slack; docs/release.md, "Relief")."""


@dataclass(frozen=True)
class RateLimitResult:
    """A plan's tensions after the rate limit.

    Attributes:
        tau: (N, m) tensions [N]; lam: (N, r) null-space coordinates [N].
        changed: (N,) bool, samples the rate limit moved.
        violation: index of the first sample whose step still exceeds the limit (no
            rate-limited solution exists around it), or None.
    """

    tau: np.ndarray
    lam: np.ndarray
    changed: np.ndarray
    violation: int | None


def step_excess(t: np.ndarray, tau: np.ndarray, tau_rate: float) -> np.ndarray:
    """(N,) how far the step into each sample exceeds tau_rate (t_j - t_{j-1}) [N]
    (0 at sample 0, and where either side is not found)."""
    out = np.zeros(t.shape[0])
    if t.shape[0] > 1:
        with np.errstate(invalid="ignore"):
            step = np.max(np.abs(np.diff(tau, axis=0)), axis=1) - tau_rate * np.diff(t)
        out[1:] = np.where(np.isfinite(step), np.maximum(step, 0.0), 0.0)
    return out


def tau_k_rises(tau_k: np.ndarray) -> np.ndarray:
    """(N,) how far tau_k rises in the step into each sample [N] (0 at sample 0, where it
    falls, and where either side is not found)."""
    out = np.zeros(tau_k.shape[0])
    if tau_k.shape[0] > 1:
        with np.errstate(invalid="ignore"):
            d = np.diff(tau_k)
        out[1:] = np.where(np.isfinite(d), np.maximum(d, 0.0), 0.0)
    return out


def limit_tension_rate(
    t: np.ndarray,
    tau_p: np.ndarray,
    nb: np.ndarray,
    t_min: np.ndarray,
    t_max: np.ndarray,
    tau: np.ndarray,
    lam: np.ndarray,
    tau_rate: float = TAU_RATE,
    *,
    monotone: int | None = None,
) -> RateLimitResult:
    """Rate-limit the per-sample optimal tensions of a plan (module docstring).

    Args:
        t: (N,) sample times [s], increasing.
        tau_p: (N, m) pseudo-inverse tensions [N]; nb: (N, m, r) orthonormal null-space
            bases (the decomposition of each sample's statics).
        t_min, t_max: (m,) or (N, m) bounds [N] (t_max may be +inf).
        tau, lam: (N, m), (N, r) the per-sample optimum (NaN where not found).
        tau_rate: largest rate of any tension [N/s], > 0.
        monotone: 0-based index of a cable whose tension must not rise (the released
            cable), or None.

    Returns:
        A :class:`RateLimitResult`; ``tau`` is the input where nothing had to change.
    """
    rate = float(tau_rate)
    if not (math.isfinite(rate) and rate > 0.0):
        raise InputError(f"tau_rate: must be a finite rate > 0 [N/s], got {tau_rate!r}")
    t = np.asarray(t, dtype=float)
    n, m = tau.shape
    lo = np.broadcast_to(np.asarray(t_min, dtype=float), (n, m))
    hi = np.broadcast_to(np.asarray(t_max, dtype=float), (n, m))
    tau, lam = tau.copy(), lam.copy()
    changed = np.zeros(n, dtype=bool)
    found = np.isfinite(tau).all(axis=1)
    violation = None
    given_up = 0  # steps up to here that no window could smooth are left as they are
    for _ in range(n):  # each pass repairs, or gives up on, the first remaining bad step
        excess = step_excess(t, tau, rate) > RATE_TOL
        if monotone is not None:
            excess |= tau_k_rises(tau[:, monotone]) > MONO_TOL
        bad = np.nonzero(excess)[0]
        bad = bad[bad > given_up]
        if not bad.size:
            break
        j = int(bad[0])
        jump = max(float(np.max(np.abs(tau[j] - tau[j - 1]))), rate * (t[j] - t[j - 1]))
        half = max(2, math.ceil(jump / (rate * max(t[j] - t[j - 1], 1e-12))) + 2)
        widest = _window(found, j, MAX_HALF_WIDTH)
        while True:
            a, b = _window(found, j, half)
            sol = _solve_window(t, tau_p, nb, lo, hi, tau, a, b, rate, monotone)
            if sol is not None:
                tau[a:b] = tau_p[a:b] + np.einsum("wmr,wr->wm", nb[a:b], sol)
                lam[a:b] = sol
                changed[a:b] = True
                break
            if (a, b) == widest:  # no rate-limited solution around j: keep the optimum
                violation = j if violation is None else violation
                given_up = j
                break
            half = min(2 * half, MAX_HALF_WIDTH)
    return RateLimitResult(tau=tau, lam=lam, changed=changed, violation=violation)


def _window(found: np.ndarray, j: int, half: int) -> tuple[int, int]:
    """[a, b) around sample j, within the run of found samples that holds j - 1 and j."""
    n = found.shape[0]
    a, b = max(1, j - half), min(n, j + half)  # sample 0, the tensions at the flag, is held
    lost = np.nonzero(~found[a:j])[0]
    if lost.size:
        a = a + int(lost[-1]) + 1
    lost = np.nonzero(~found[j:b])[0]
    if lost.size:
        b = j + int(lost[0])
    return a, b


def _solve_window(t, tau_p, nb, lo, hi, tau, a: int, b: int, rate: float, mono=None):
    """(b - a, r) lam of the window's QP, or None when it is infeasible."""
    w, m, r = b - a, tau_p.shape[1], nb.shape[2]
    blocks = sparse.block_diag([nb[j] for j in range(a, b)], format="csr")  # (w m, w r)
    tp = tau_p[a:b].reshape(-1)
    rows, rhs = [blocks, -blocks], [hi[a:b].reshape(-1) - tp, tp - lo[a:b].reshape(-1)]
    if w > 1:  # steps inside the window: D tau, D the first difference over samples
        diff = sparse.kron(sparse.diags([-1.0, 1.0], [0, 1], shape=(w - 1, w)), sparse.eye(m))
        d_blocks = diff @ blocks
        lim = np.repeat(rate * np.diff(t[a:b]), m)
        d_tp = diff @ tp
        rows += [d_blocks, -d_blocks]
        rhs += [lim - d_tp, lim + d_tp]
    if a > 0:  # the step in from the held sample a - 1 (always: sample 0 is held)
        first = blocks[:m]
        lim = rate * (t[a] - t[a - 1])
        rows += [first, -first]
        rhs += [tau[a - 1] + lim - tp[:m], tp[:m] - tau[a - 1] + lim]
    if b < t.shape[0]:  # the step out to the held sample b
        last = blocks[-m:]
        lim = rate * (t[b] - t[b - 1])
        rows += [last, -last]
        rhs += [tau[b] + lim - tp[-m:], tp[-m:] - tau[b] + lim]
    if mono is not None:  # tau_k,j - tau_k,j-1 <= 0 along the window and at its two ends
        rows_k = blocks[mono::m]  # (w, w r): tau_k,j - tau_p,k,j of each window sample
        tp_k = tp[mono::m]
        if w > 1:
            dk = sparse.diags([-1.0, 1.0], [0, 1], shape=(w - 1, w)) @ rows_k
            rows.append(dk)
            rhs.append(-(np.diff(tp_k)))
        if a > 0:
            rows.append(rows_k[:1])
            rhs.append(np.array([tau[a - 1, mono] - tp_k[0]]))
        if b < t.shape[0]:
            rows.append(-rows_k[-1:])
            rhs.append(np.array([tp_k[-1] - tau[b, mono]]))
    A = sparse.vstack(rows, format="csc")
    bvec = np.concatenate(rhs)
    keep = np.isfinite(bvec)
    A, bvec = A[keep], bvec[keep]
    P = sparse.identity(w * r, format="csc") * 2.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in CLARABEL_SETTINGS.items():
        setattr(settings, key, value)
    solver = clarabel.DefaultSolver(
        sparse.triu(P, format="csc"),
        np.zeros(w * r),
        A.tocsc(),
        bvec,
        [clarabel.NonnegativeConeT(A.shape[0])],
        settings,
    )
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    lam = np.asarray(sol.x).reshape(w, r)
    tau_w = tau_p[a:b] + np.einsum("wmr,wr->wm", nb[a:b], lam)
    if np.any(tau_w < lo[a:b] - RATE_TOL) or np.any(tau_w > hi[a:b] + RATE_TOL):
        return None
    if mono is not None:
        seq = np.concatenate(
            [tau[a - 1 : a, mono] if a > 0 else [], tau_w[:, mono], tau[b : b + 1, mono]]
        )
        if np.any(np.diff(seq) > MONO_TOL):
            return None
    return lam
