"""Single-pose tension distribution for a 1 kHz control loop (redundancy 2).

:class:`RealtimeSolver` computes the same minimum-|tau|^2 solution as
``solve_tensions(method="polygon")`` for one pose at a time, W(x) included, with
preallocated buffers and no per-call validation of the robot. It is what the
controller calls at every period; the batched solver is for offline work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model import get_model
from ..polygon import FEAS_TOL, decompose
from ..robot import Robot

__all__ = ["RealtimeResult", "RealtimeSolver"]


@dataclass(frozen=True)
class RealtimeResult:
    """One pose's solution.

    Attributes:
        tau: tensions (m,) [N], NaN when not found.
        lam: null-space coordinates (2,) [N].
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


class RealtimeSolver:
    """Minimum-norm tension distribution at one pose, for m = 8 (r = 2).

    Args:
        robot: the robot; its bounds are the defaults.
        codegen: use the compiled model (falls back to the interpreted one).
    """

    def __init__(self, robot: Robot, *, codegen: bool = True) -> None:
        if robot.redundancy != 2:
            raise InputError(
                f"RealtimeSolver needs m = 8 cables (redundancy 2), "
                f"robot {robot.name!r} has m = {robot.m}"
            )
        self.robot = robot
        self.model = get_model(robot, codegen=codegen)
        self.m = robot.m
        self.t_min = robot.t_min.copy()
        self.t_max = robot.t_max.copy()

    def solve(
        self,
        pose: np.ndarray,
        t_min: np.ndarray | None = None,
        t_max: np.ndarray | None = None,
        w_ext: np.ndarray | None = None,
    ) -> RealtimeResult:
        """Tensions at ``pose`` (6,) [m, rad] with bounds (m,) [N]; w_ext default gravity."""
        lo = self.t_min if t_min is None else t_min
        hi = self.t_max if t_max is None else t_max
        W, w, tau_p, nb, err = self.model.tda_one(pose, w_ext)
        W, w = W.copy(), w.copy()
        if err < 1e-11 and np.isfinite(err):
            tau_p, nb = tau_p.copy(), nb.copy()
        else:
            tau_p, nb = self._decompose(W, w)
        if tau_p is None:
            nan = np.full(self.m, np.nan)
            return RealtimeResult(
                nan, np.full(2, np.nan), False, W, w, nan, np.full((self.m, 2), np.nan)
            )
        lam = self._min_norm(tau_p, nb, lo, hi)
        if lam is None:
            return RealtimeResult(
                np.full(self.m, np.nan), np.full(2, np.nan), False, W, w, tau_p, nb
            )
        return RealtimeResult(tau_p + nb @ lam, lam, True, W, w, tau_p, nb)

    @staticmethod
    def _decompose(W: np.ndarray, w: np.ndarray):
        dec = decompose(W[None], w[None])
        if not dec.ok[0]:
            return None, None
        return dec.tau_p[0], dec.N[0]

    def _min_norm(self, tau_p, nb, lo, hi):
        tol = FEAS_TOL
        up = hi - tau_p  # N_i lam <= up_i
        dn = tau_p - lo  # -N_i lam <= dn_i
        if up.min() >= -tol and dn.min() >= -tol:
            return np.zeros(2)
        a = np.concatenate([nb, -nb])
        c = np.concatenate([up, dn])
        nrm2 = np.einsum("ij,ij->i", a, a)
        with np.errstate(all="ignore"):
            viol = np.nonzero(c < -tol)[0]
            proj = a[viol] * (c[viol] / nrm2[viol])[:, None]
            slack = proj @ a.T - c
            ok = np.all(slack <= tol, axis=1)
            if ok.any():
                cand = proj[ok]
                return cand[np.argmin(np.einsum("ij,ij->i", cand, cand))]
            # vertices: pairs of lines, at least one of them violated by the origin
            pi, pj = self._pairs_for(viol)
            a1, a2 = a[pi], a[pj]
            det = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
            good = np.abs(det) > 1e-12 * np.sqrt(nrm2[pi] * nrm2[pj])
            det = np.where(good, det, np.nan)
            c1, c2 = c[pi], c[pj]
            v = np.column_stack(
                [(c1 * a2[:, 1] - c2 * a1[:, 1]) / det, (a1[:, 0] * c2 - a2[:, 0] * c1) / det]
            )
            feas = np.all(v @ a.T - c <= tol, axis=1)
        if not feas.any():
            return None
        v = v[feas]
        return v[np.argmin(np.einsum("ij,ij->i", v, v))]

    def _pairs_for(self, viol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m2 = 2 * self.m
        # rows are ordered [upper_0..upper_{m-1}, lower_0..lower_{m-1}] here
        k = np.arange(m2)
        pi = np.repeat(viol, m2)
        pj = np.tile(k, viol.size)
        keep = (pi % self.m) != (pj % self.m)
        return pi[keep], pj[keep]
