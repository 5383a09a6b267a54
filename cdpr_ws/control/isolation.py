"""Which cable a contact is on: the ``wrench`` and ``wrench_length`` isolation rules
(docs/control.md#isolation)."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..drive import WinchModel
from ..model import compile_or_keep, get_model
from ..robot import Robot
from .config import ControllerConfig


class _Isolation:
    """The ``wrench`` isolation rule (docs/control.md#isolation) as one compiled call.

    A hand on cable k bends it: the cable pulls the platform along its lower segment
    C -> B_k instead of B_k -> A_k, still through its anchor B_k. With the straight-cable
    W at the platform's pose x, the residual wrench e = w_ext(x) + W(x) tau_m is then
    tau_k (w_k - w'_k): a single force through B_k, whose moment about B_k,
    T_k e = e_m - (R b_k) x e_f, is zero (3 constraints; localisation.py's
    r_k = -(w_ext + sum_{i != k} tau_i w_i) is a force through B_k exactly when
    T_k e = 0, since T_k w_k = 0). For another cable j it is (B_k - B_j) x e_f.

    * The pose: the hand moves the platform (4.6 cm and 9 degrees of tilt at
      [1, 1, 0.5] m with 28 N on cable 1), which changes W by as much as the contact
      does, so the fit is made at each candidate's estimate of the pose,
      x_k = x_d + dx_k, dx_k the least-squares solution of J_-k dx = dl_-k over the other
      cables, dl = L0(q) (1 + tau_m / ES) - l_d - l(x_d) (the winch model's stretched
      lengths; cable k's path is bent, so it is left out).
    * A payload error adds delta * w_p, w_p = [e_z; (R c) x e_z] (a vertical force
      through the centre of mass c): its moment v_k = T_k w_p is fitted out too.

    * The force through B_k is the bent cable's pull: |tau_k u_k - e_f + delta e_z| = tau_k
      with the measured tau_k (the 4th constraint; it separates the paired cable, whose
      anchor lies near the line of a horizontal push on CRAFT).

    The misfit of candidate k under equal, independent tension noise (sigma = 1 N) is the
    weighted least-squares residual of the best (F through B_k, delta), plus the
    magnitude's:

        chi_k = c^T M^-1 c - delta c^T M^-1 v + (|tau_k u_k - e_f + delta e_z| - tau_k)^2,
        c = T_k e,  v = T_k w_p,  M = T_k W W^T T_k^T,  delta = c^T M^-1 v / v^T M^-1 v
        (all at x_k)                                                          [N^2]

    (without the payload term and the magnitude, c^T M^-1 c is the chi_0 of
    :func:`cdpr_ws.localisation.estimate_contact` with sigma = 1 N).

    * ``lengths`` (the ``wrench_length`` rule, docs/control.md#isolation-lengths): a bend
      lengthens cable k's path, so the stretched lengths dl of the other cables agree
      with one pose and cable k's is longer than that pose's straight cable. With
      dx_k the fit above (at x_d, linear), r = dl - J dx_k: the 7 other cables' misfit
      |r_-k|^2 and, for a shorter cable k (r_k < 0), r_k^2 are added, both over
      sigma_l^2 (``ControllerConfig.isolation_length_sigma``; a per-cable ES error of
      30 % is a few millimetres of stretch): chi_k + (|r_-k|^2 + min(r_k, 0)^2) / sigma_l^2.

    * The platform's acceleration: Newton's law W tau + w_ext = m a, so the residual
      wrench of a translating platform is e = w_ext + W tau - [m a; (R c) x m a], with
      a the desired acceleration (a controlled stop's or a release's deceleration is
      up to 1.6 m/s^2 on the campaign's moves, 16 N on CRAFT's 10 kg platform: more
      than the hand's push; docs/control.md#rename).

    Inputs: x_d (6) [m, rad], the low-passed measured tensions (m) [N], the drum angles
    q (m) [rad], this period's tensions tau_m (m) [N], the desired acceleration of the
    platform's reference point (3) [m/s^2]. Output: chi (m) [N^2].
    """

    def __init__(
        self, robot: Robot, winch: WinchModel, cfg: ControllerConfig, use_lengths: bool = False
    ) -> None:
        m = robot.m
        self.m = m
        model = get_model(robot)
        x = model.x_sym
        sx = ca.SX.sym
        tau, q, tm, acc = sx("tau", m), sx("q", m), sx("tm", m), sx("acc", 3)
        lengths = model.lengths_sym
        l0 = ca.DM(winch.length_zero) - ca.DM(winch.drum_radius) * q
        dl = l0 * (1.0 + tm / winch.es) - ca.DM(winch.drum_to_exit) - lengths
        jac = ca.jacobian(lengths, x)  # m x 6
        wrench = ca.Function("w", [x], [model.W_sym, model.w_g_sym])
        ez = ca.DM([0.0, 0.0, 1.0])
        chis = []
        for k in range(m):
            keep = [i for i in range(m) if i != k]
            jk = jac[keep, :]
            dxk = ca.solve(jk.T @ jk, jk.T @ dl[keep])
            xk = x + dxk
            w_mat, w_g = wrench(xk)
            rot = _rotation_of(model, xk)
            f_in = robot.mass * acc  # the platform's inertia (translation)
            e = w_mat @ tau + w_g - ca.vertcat(f_in, ca.cross(rot @ ca.DM(robot.com), f_in))
            w_p = ca.vertcat(ez, ca.cross(rot @ ca.DM(robot.com), ez))
            # T_k = [-[r_B]x, I]: the moment about B_k of a wrench [f; n] is n - r_B x f
            t_k = ca.horzcat(-ca.skew(rot @ ca.DM(robot.b[k])), ca.SX.eye(3))
            tw = t_k @ w_mat  # 3 x m, column k zero
            mat = tw @ tw.T
            c, v = t_k @ e, t_k @ w_p
            mc, mv = ca.solve(mat, c), ca.solve(mat, v)
            delta = ca.dot(c, mv) / ca.dot(v, mv)  # the payload error's vertical force [N]
            moment = ca.dot(c, mc) - ca.dot(c, mv) * delta
            # the force through B_k is the bent cable's pull: |F| = tau_k (4th constraint)
            pull = tau[k] * w_mat[0:3, k] - (e[0:3] - delta * ez)
            chi = moment + (ca.norm_2(pull) - tau[k]) ** 2
            if use_lengths:
                r = dl - jac @ dxk  # the stretched lengths' misfit to the pose fit [m]
                short = ca.fmin(r[k], 0.0)  # a bent cable is never shorter than straight
                chi += (ca.sumsqr(r[keep]) + short**2) / cfg.isolation_length_sigma**2
            chis.append(chi)
        fun = ca.Function(
            "cdpr_ctrl_isolation", [x, tau, q, tm, acc], [ca.densify(ca.vertcat(*chis))]
        )
        self.symbolic = fun
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrliso")
        self.function = fun
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(6), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(3)]
        self._out = np.zeros(m)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        self._buf = buf

    def __call__(self, x, tau, q, tm, acc=None) -> np.ndarray:
        """The misfits chi (m) [N^2], a fresh array (``acc`` None: at rest)."""
        i = self._in
        i[0][:] = x
        i[1][:] = tau
        i[2][:] = q
        i[3][:] = tm
        i[4][:] = 0.0 if acc is None else acc
        self._trigger()
        return self._out.copy()


def _rotation_of(model: Any, x: Any) -> Any:
    """R(x) of the model's rotation convention, for a symbolic pose x."""
    return ca.substitute(model.R_sym, model.x_sym, x)
