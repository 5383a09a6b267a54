"""Locating a contact on a cable from the robot's own sensors: position x and force f.

Theory, assumptions and evidence: docs/collision.md, "Locating the contact".

A hand pushing cable k at a point C bends it into two straight segments A_k -> C and
C -> B_k. The contact is frictionless, so the cable keeps one tension tau_k on both sides,
and the tension sensor at the anchor B_k reads it. The cable now pulls the platform along
the LOWER segment, from B_k towards C, not from B_k towards A_k. Statics of the platform
(held at its pose) give the force of cable k from the other cables::

    w_k = -(w_ext + sum_{i != k} tau_i w_i)            (6 equations)
    w_k = G F,   G = [I; [r_B]x],   F = tau_k u_BC     (the force F [N] acts at B_k)

``r_B = R b_k`` is the anchor's moment arm about the platform origin (base frame). With m
cables the wrench is known from m - 1 measured tensions, and it has 6 components for 3
unknowns; the measured tau_k adds |F| = tau_k. The estimate of F is the maximum
likelihood one under Gaussian tension noise (weighted least squares, below). Its direction
u = F / |F| is the lower segment's; the path length L = |A_k C| + |C B_k| of the cable
(from the winch encoder, through the cable's elasticity) puts C on that ray::

    C = B_k + s u,   s = (L^2 - |A_k B_k|^2) / (2 (L - u . (A_k - B_k)))

and then::

    x = (C - A_k) . (B_k - A_k) / |A_k B_k|^2     (the collision model's contact fraction)
    f = |F| |u_CA + u_CB|                          (the hand force, along the bisector)

Maximum likelihood. With the tensions measured with independent noise of std sigma_i,
w_k has covariance S = W_-k diag(sigma_-k^2) W_-k^T, and the negative log-likelihood of F
is, up to a constant,

    J(F) = (F - g)^T A (F - g) + (|F| - tau_k)^2 / sigma_k^2 + chi0,
    A = G^T S^-1 G,   g = A^-1 G^T S^-1 w_k (the weighted least-squares force),

with chi0 the weighted residual of that fit. Its stationary point solves
A (F - g) + mu F = 0 with mu = (|F| - tau_k) / (sigma_k^2 |F|), so F = (A + mu I)^-1 A g:
in the eigenbasis of A (precomputed per pose), one scalar equation in mu, strictly
increasing on (-lambda_min, 1/sigma_k^2) where its root lies. A bracketed Newton
iteration (:data:`MU_STEPS` steps) solves it to machine precision (tested).
The covariance of F is (A + u u^T / sigma_k^2)^-1, the path length's is sigma_L^2, and the
covariance of (x, f) follows by the exact Jacobian of the map (F, L) -> (x, f): the
Cramer-Rao bound, evaluated at the estimate. :func:`contact_crb` evaluates the same bound
at a TRUE contact (the forward contact model of :mod:`cdpr_ws.collision`).

ASSUMPTIONS (each one stated again in the docs):

* quasi-static: the platform is held at the given pose (no acceleration); the pose and the
  model (W, w_ext, the mass) are exact;
* one frictionless point contact, on cable k only, between A_k and B_k;
* massless, straight cable segments (no sag), every other cable taut;
* the path length is known: the winch's unstretched length L0 converted through the
  elastic model (:func:`path_length_from_encoder`); its noise sigma_L combines the encoder
  quantisation and the tension noise through that conversion, treated as independent of
  the tension noise (a simplification: the conversion uses tau_k);
* tension noise: independent, zero mean, std sigma_i (the paper's +/-2 N band as a
  uniform distribution: variance 4/3 N^2), independent from sample to sample.
* model errors (:class:`ModelError`, on by default): the ES of the length conversion is
  known to +/-30 % (the path length errs by L |tau_k - tau_tare| / ES times 0.173), and
  the measured tau_k differs from the platform-side segment's by 5 % (friction at the
  contact; in the |F| = tau_k constraint and in the length conversion). They do not
  average out. ``ModelError.none()`` gives the sensor-noise bound alone (the CRB of
  :func:`contact_crb`, which stays a sensor-noise bound).

``confident`` means z std within the tolerances with z = 4 by default (why 4 and not 3:
:func:`estimate_contact`); an empirical guarantee over a 490,000-draw campaign, not a
proof.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .collision import admissible_force, deflection_exact, delta_tau_exact
from .detection import DetectionStep
from .errors import InputError
from .model import as_poses, get_model
from .robot import Robot
from .tension import solve_tensions

__all__ = [
    "ENCODER_STEP",
    "FLAG_BITS",
    "ContactCrb",
    "ContactEstimate",
    "ContactLocaliser",
    "ContactState",
    "LocalisedDetector",
    "LocalisedSpec",
    "LocalisedTrace",
    "LocaliserStep",
    "ModelError",
    "SensorNoise",
    "contact_crb",
    "contact_state",
    "estimate_contact",
    "path_length_from_encoder",
]

PAPER_TENSION_STD = math.sqrt(4.0 / 3.0)
"""The paper's +/-2 N tension band (section 5.2) read as a uniform distribution [N]."""

ENCODER_COUNTS = 16384
ENCODER_GEAR = 5.0
ENCODER_DRUM_RADIUS = 0.03
ENCODER_STEP = 2.0 * math.pi * ENCODER_DRUM_RADIUS / (ENCODER_COUNTS * ENCODER_GEAR)
"""Cable length per encoder count [m]: ASSUMPTION, the paper gives no encoder. A
4096-line incremental encoder read in quadrature (16384 counts per motor turn), the
1:5 gearbox and the 30 mm drum of cdpr_ws/robots/craft.toml: 2.30e-6 m."""

FLAG_SMALL_EXCESS = 1
FLAG_GEOMETRY = 2
FLAG_INCONSISTENT = 4
FLAG_SLACK = 8
FLAG_UNCERTAIN_X = 16
FLAG_UNCERTAIN_F = 32
FLAG_NONFINITE = 64
FLAG_BITS: dict[int, str] = {
    FLAG_SMALL_EXCESS: "path-length excess below z sigma_L: no measurable bend",
    FLAG_GEOMETRY: "no contact point on the lower-segment ray (s, x out of range)",
    FLAG_INCONSISTENT: "chi^2 above its quantile: the data do not fit one contact here",
    FLAG_SLACK: "a measured tension is below the slack floor t_min + z sigma",
    FLAG_UNCERTAIN_X: "z std(x) > x_tol",
    FLAG_UNCERTAIN_F: "z std(f) > f_tol",
    FLAG_NONFINITE: "non-finite measurement or estimate",
}
"""What each bit of ``ContactEstimate.flags`` means."""
ES_REL_STD = 0.3 / math.sqrt(3.0)
"""Relative std of a cable's ES [-]: the realistic plant's +/-30 % per-cable spread
(docs/simulation.md#mismatch) read as a uniform distribution, 0.173."""
CONTACT_REL_STD = 0.05
"""Relative std of the tension equality across the contact, |F| = tau_k [-].
ASSUMPTION (docs/collision.md, "What the covariance holds"): a glove's friction on the
cable (mu 0.1-0.3) over the bend angle beta (f / tau, 0.1-0.5 rad at the contacts that
matter) makes the two segments' tensions differ by a factor exp(mu beta), that is 1-15 %;
5 % is the middle of that range. The simulated plant's contact is frictionless."""
_UNOBSERVABLE = FLAG_SMALL_EXCESS | FLAG_GEOMETRY | FLAG_NONFINITE
MU_STEPS = 6
"""Newton steps on the scalar mu of the maximum-likelihood force (4 suffice in every
case tested)."""


# ---------------------------------------------------------------------------- noise
@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise of the estimator and of the Cramer-Rao bound.

    Attributes:
        tension_std: std of each tension measurement [N], scalar or (m,); default the
            paper's +/-2 N as a uniform distribution, sqrt(4/3) = 1.155 N.
        encoder_step: cable length per encoder count [m] (uniform quantisation, variance
            step^2 / 12); default :data:`ENCODER_STEP`.
        es: the stiffness product [N] used to turn the encoder's unstretched length into
            the path length (:func:`path_length_from_encoder`); the tension noise then
            enters the path length as L sigma_k / ES. ``inf`` leaves that term out.
    """

    tension_std: Any = PAPER_TENSION_STD
    encoder_step: float = ENCODER_STEP
    es: float = 625.0

    def __post_init__(self) -> None:
        std = np.asarray(self.tension_std, dtype=float)
        if std.ndim > 1 or not np.all(np.isfinite(std)) or np.any(std <= 0):
            raise InputError(
                f"SensorNoise: tension_std must be a finite std > 0 [N] (scalar or (m,)), "
                f"got {self.tension_std!r}"
            )
        if not (math.isfinite(self.encoder_step) and self.encoder_step >= 0):
            raise InputError(
                f"SensorNoise: encoder_step must be a finite length >= 0 [m], "
                f"got {self.encoder_step!r}"
            )
        if not (self.es > 0):
            raise InputError(f"SensorNoise: es must be > 0 [N] (or inf), got {self.es!r}")
        object.__setattr__(self, "encoder_step", float(self.encoder_step))
        object.__setattr__(self, "es", float(self.es))

    @classmethod
    def for_robot(cls, robot: Robot, **kwargs: Any) -> SensorNoise:
        """The default noise, with the robot's ES (cable.es_calibrated, the one of the
        contact model) for the length conversion."""
        kwargs.setdefault("es", robot.cable.es_calibrated)
        return cls(**kwargs)

    def tension_stds(self, m: int) -> np.ndarray:
        """Per-cable tension std, (m,) [N]."""
        std = np.asarray(self.tension_std, dtype=float)
        if std.ndim == 1 and std.shape[0] != m:
            raise InputError(f"SensorNoise: tension_std has {std.shape[0]} values, robot has {m}")
        return np.broadcast_to(std, (m,)).astype(float)

    def length_std(self, path_length: Any, tension_std: Any) -> np.ndarray:
        """Std of the path length [m]: sqrt(step^2 / 12 + (L sigma_tau / ES)^2)."""
        path_length = np.asarray(path_length, dtype=float)
        elastic = path_length * np.asarray(tension_std, dtype=float) / self.es
        return np.sqrt(self.encoder_step**2 / 12.0 + elastic**2)

    def averaged(self, n: int) -> SensorNoise:
        """The noise of the mean of n independent samples: tension std / sqrt(n).

        The quantisation of a static length does not average out; it is kept.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"SensorNoise.averaged: n must be an integer >= 1, got {n!r}")
        return replace(self, tension_std=np.asarray(self.tension_std, float) / math.sqrt(n))


@dataclass(frozen=True)
class ModelError:
    """Model errors the estimate's covariance and confidence carry (issue 22 §8).

    Unlike the sensor noise these errors do not average out over samples: they are
    systematic for one cable and one contact, so :meth:`SensorNoise.averaged` leaves them.

    Attributes:
        es_rel_std: relative std of the ES used to turn the encoder's unstretched length
            into the path length (default :data:`ES_REL_STD`, the +/-30 % spread). The
            path length then errs by L |tau_k - tau_tare| / ES times it, with tau_tare the
            tension at which the lengths were tared (0 when they were not: the whole
            stretch counts).
        contact_rel_std: relative std of the measured tau_k against the platform-side
            segment's (default :data:`CONTACT_REL_STD`): the constraint |F| = tau_k has
            variance sigma_k^2 + (contact_rel_std tau_k)^2, and the path length, which
            the elastic conversion takes from tau_k, errs by L tau_k / ES times it.
    """

    es_rel_std: float = ES_REL_STD
    contact_rel_std: float = CONTACT_REL_STD

    def __post_init__(self) -> None:
        for name in ("es_rel_std", "contact_rel_std"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"ModelError: {name} must be a number in [0, 1), got {v!r}")
            if not 0.0 <= float(v) < 1.0:
                raise InputError(f"ModelError: {name} must be in [0, 1), got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def none(cls) -> ModelError:
        """No model error: the covariance is the sensor-noise (Cramer-Rao) bound alone."""
        return cls(es_rel_std=0.0, contact_rel_std=0.0)

    def length_var(self, path_length: Any, tau_k: Any, tare_tension: Any, es: float) -> Any:
        """Variance of the path length from the model errors [m^2]: the ES error on the
        stretch since the tare, and the contact's tension error, which the elastic
        conversion L0 (1 + tau_k / ES) carries into the length."""
        stretch = path_length * (tau_k - tare_tension) / es
        contact = path_length * tau_k / es
        return (self.es_rel_std * stretch) ** 2 + (self.contact_rel_std * contact) ** 2

    def tension_var(self, tau_k: Any) -> Any:
        """Variance added to the |F| = tau_k constraint [N^2]."""
        return (self.contact_rel_std * tau_k) ** 2


def _model_error(value: Any) -> ModelError:
    if value is None:
        return ModelError()
    if not isinstance(value, ModelError):
        raise InputError(
            f"model_error: expected a ModelError (or None: the default), got {value!r}"
        )
    return value


def _tare(value: Any) -> Any:
    """The tare tension of the touched cable: 0.0 (not tared) or finite [N]."""
    if value is None:
        return 0.0
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"tare_tension: must be finite tensions [N], got {value!r}")
    return float(arr) if arr.ndim == 0 else arr


def path_length_from_encoder(
    rest_length: Any, tau: Any, es: float, drum_to_exit: float = 0.0
) -> np.ndarray:
    """Path length A -> B of a cable from its unstretched length [m].

    The winch knows the unstretched length L0 of cable between the drum and the anchor
    (L0 = L_zero - r_d q); Hooke's law, tau = ES (L + l_d - L0) / L0 (the plant of
    cdpr_ws.sim), gives the path length L = L0 (1 + tau / ES) - l_d.

    Args:
        rest_length: unstretched length L0 [m].
        tau: measured tension [N].
        es: stiffness product ES [N].
        drum_to_exit: length l_d between the drum and the exit point [m].
    """
    return np.asarray(rest_length, float) * (1.0 + np.asarray(tau, float) / es) - drum_to_exit


# ------------------------------------------------------------- component-wise algebra
# 3-vectors are tuples of components; a component is a float (the streaming path) or an
# (N,) array (the batch path). The same code serves both; ``** 0.5`` is the square root.
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


def _matvec(m, v):
    r0, r1, r2 = m
    v0, v1, v2 = v
    return (
        r0[0] * v0 + r0[1] * v1 + r0[2] * v2,
        r1[0] * v0 + r1[1] * v1 + r1[2] * v2,
        r2[0] * v0 + r2[1] * v1 + r2[2] * v2,
    )


def _rank_one_down(m, v, den):
    """m - v v^T / den for a symmetric 3x3 m (nested 3-tuples)."""
    v0, v1, v2 = v
    a0, a1, a2 = v0 / den, v1 / den, v2 / den
    r0, r1, r2 = m
    return (
        (r0[0] - v0 * a0, r0[1] - v0 * a1, r0[2] - v0 * a2),
        (r1[0] - v1 * a0, r1[1] - v1 * a1, r1[2] - v1 * a2),
        (r2[0] - v2 * a0, r2[1] - v2 * a1, r2[2] - v2 * a2),
    )


def _pick(cond, a, b):
    """a where cond else b, for floats and for arrays."""
    if isinstance(cond, np.ndarray):
        return np.where(cond, a, b)
    return a if cond else b


def _solve_force(gh, lam, tau_k, var_k):
    """Maximum-likelihood force: min (F-g)^T A (F-g) + (|F| - tau_k)^2 / var_k.

    In the eigenbasis of A (eigenvalues lam, ascending; gh = g in that basis), the
    stationary point is F_i = lam_i gh_i / (lam_i + mu) with
    phi(mu) = mu var_k - 1 + tau_k / |F(mu)| = 0. phi is strictly increasing for
    mu > -lam_0, negative near -lam_0 and >= 0 at 1/var_k (tau_k >= 0), so Newton steps
    kept inside that bracket (halfway to the bound when a step leaves it) converge.

    Returns F in the eigenbasis, |F| and the cost without chi0.
    """
    l0, l1, l2 = lam
    g0, g1, g2 = gh
    lo = -l0
    hi = 1.0 / var_k
    mu = 0.0 * g0
    for _ in range(MU_STEPS):
        d0, d1, d2 = l0 + mu, l1 + mu, l2 + mu
        f0, f1, f2 = l0 * g0 / d0, l1 * g1 / d1, l2 * g2 / d2
        n2 = f0 * f0 + f1 * f1 + f2 * f2
        n = n2**0.5
        phi = mu * var_k - 1.0 + tau_k / n
        dphi = var_k + tau_k * (f0 * f0 / d0 + f1 * f1 / d1 + f2 * f2 / d2) / (n2 * n)
        neg = phi < 0
        lo = _pick(neg, mu, lo)
        hi = _pick(neg, hi, mu)
        new = mu - phi / dphi
        new = _pick(new <= lo, 0.5 * (mu + lo), _pick(new >= hi, 0.5 * (mu + hi), new))
        mu = _pick(phi == 0, mu, new)
    f = (l0 * g0 / (l0 + mu), l1 * g1 / (l1 + mu), l2 * g2 / (l2 + mu))
    n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) ** 0.5
    cost = mu * mu * (f[0] * f[0] / l0 + f[1] * f[1] / l1 + f[2] * f[2] / l2)
    cost = cost + (n - tau_k) ** 2 / var_k
    return f, n, cost


def _geometry(n, u, length, a, b):
    """Contact point and (x, f) with their derivatives w.r.t. (F, L).

    Args: |F| n, u = F/n, path length L, exit point a, anchor b (3-tuples).
    Returns: x, f, C, s, dx/dF (3-tuple), dx/dL, df/dF (3-tuple), df/dL.
    """
    ab = _sub(a, b)
    ab2 = _dot(ab, ab)
    uab = _dot(u, ab)
    den = 2.0 * (length - uab)
    s = (length * length - ab2) / den
    c = _add(b, _scale(u, s))
    x = -_dot(_sub(c, a), ab) / ab2
    ca = _sub(a, c)
    lca = _dot(ca, ca) ** 0.5
    uca = _scale(ca, 1.0 / lca)
    w = _sub(uca, u)
    nw = _dot(w, w) ** 0.5
    f = n * nw
    # derivatives. P_u = I - u u^T; du/dF = P_u / n
    ds_dl = 2.0 * (length - s) / den
    pab = _sub(ab, _scale(u, uab))  # P_u ab
    ds_dF = _scale(pab, 2.0 * s / (den * n))
    # dC/dF = u ds_dF^T + (s / n) P_u ; dC/dL = u ds_dl
    # dx = -ab . dC / ab2
    dx_dF = _scale(_add(_scale(ds_dF, uab), _scale(pab, s / n)), -1.0 / ab2)
    dx_dl = -uab * ds_dl / ab2
    # f = n |w|, w = uca - u, duca = -(P_uca / lca) dC, du = P_u dF / n
    wh = _scale(w, 1.0 / nw)
    q = _scale(_sub(wh, _scale(uca, _dot(uca, wh))), -1.0 / lca)  # (-P_uca/lca)^T wh
    qu = _dot(q, u)
    # q^T dC/dF = qu ds_dF^T + (s/n) (P_u q)^T ; wh^T du/dF = (P_u wh)^T / n
    pq = _sub(q, _scale(u, qu))
    pw = _sub(wh, _scale(u, _dot(u, wh)))
    df_dF = _add(
        _scale(u, nw),
        _scale(_sub(_add(_scale(ds_dF, qu), _scale(pq, s / n)), _scale(pw, 1.0 / n)), n),
    )
    df_dl = n * qu * ds_dl
    return x, f, c, s, dx_dF, dx_dl, df_dF, df_dl


def _covariance(cf, var_l, dx_dF, dx_dl, df_dF, df_dl):
    """(var x, cov xf, var f) from cov F (3x3 tuple), var L and the Jacobian rows."""
    cx = _matvec(cf, dx_dF)
    cfv = _matvec(cf, df_dF)
    vxx = _dot(dx_dF, cx) + dx_dl * dx_dl * var_l
    vxf = _dot(df_dF, cx) + dx_dl * df_dl * var_l
    vff = _dot(df_dF, cfv) + df_dl * df_dl * var_l
    return vxx, vxf, vff


# ------------------------------------------------------------------ preparation
def _chi2_quantile(p: float, dof: int) -> float:
    """Quantile of the chi^2 distribution with 4 degrees of freedom (closed-form CDF).

    F(x) = 1 - exp(-x/2) (1 + x/2); with y = x/2 the quantile solves
    ln(1 + y) - y = ln(1 - p), by Newton's method from above (the function is concave
    and decreasing for y > 0, so the iterates decrease monotonically to the root).
    """
    if dof != 4:  # pragma: no cover - the estimator has 4
        raise InputError(f"_chi2_quantile: only 4 degrees of freedom, got {dof}")
    target = math.log1p(-p)
    y = -target + math.log1p(-target) + 1.0  # above the root
    for _ in range(100):
        step = (math.log1p(y) - y - target) / (-y / (1.0 + y))
        y -= step
        if abs(step) <= 1e-15 * y:
            break
    return 2.0 * y


def _check_cable(cable: Any, m: int) -> int:
    if isinstance(cable, bool) or not isinstance(cable, (int, np.integer)):
        raise InputError(f"cable: expected a cable number 1..{m}, got {cable!r}")
    if not 1 <= int(cable) <= m:
        raise InputError(f"cable: no cable {int(cable)}; cables are numbered 1..{m}")
    return int(cable) - 1


@dataclass(frozen=True, eq=False)
class _Prepared:
    """Per-pose quantities for cable k (batched over N poses)."""

    k: int
    others: np.ndarray  # (m-1,) indices
    K: np.ndarray  # (N, 9, m-1): rows 0-2 the WLS force in the eigenbasis of A, rows 3-8
    # the whitened residual
    c: np.ndarray  # (N, 9)
    lam: np.ndarray  # (N, 3) eigenvalues of A, ascending
    Q: np.ndarray  # (N, 3, 3) eigenvectors of A (columns)
    Ainv: np.ndarray  # (N, 3, 3)
    a: np.ndarray  # (N, 3) exit point
    b: np.ndarray  # (N, 3) anchor point, base frame
    length: np.ndarray  # (N,) straight length |A B|
    cond: np.ndarray  # (N,) condition number of S


def _prepare(
    robot: Robot,
    poses: np.ndarray,
    k: int,
    w_ext: Any,
    tension_std: np.ndarray,
    tau_ref: np.ndarray | None = None,
) -> _Prepared:
    st = get_model(robot).statics(poses)
    n, m = st.lengths.shape
    if tau_ref is not None:  # the wrench that tau_ref balances: w_ext = -W tau_ref
        w = -np.einsum("nij,j->ni", st.W, np.asarray(tau_ref, dtype=float))
    elif w_ext is None:
        w = st.w_g
    else:
        try:
            w = np.broadcast_to(np.asarray(w_ext, dtype=float), (n, 6)).copy()
        except ValueError as err:
            raise InputError(
                f"w_ext: expected (6,) or (N, 6) [N, N m], got {np.shape(w_ext)}"
            ) from err
        if not np.all(np.isfinite(w)):
            raise InputError("w_ext must be finite")
    others = np.array([i for i in range(m) if i != k])
    wo = st.W[:, :, others]  # (N, 6, m-1)
    var_o = tension_std[others] ** 2
    s_mat = np.einsum("nij,j,nkj->nik", wo, var_o, wo)
    a_pt = np.broadcast_to(robot.a[k], (n, 3)).copy()
    b_pt = a_pt - st.lengths[:, k, None] * st.u[:, k, :]
    r_b = b_pt - poses[:, :3]
    g_mat = np.zeros((n, 6, 3))
    g_mat[:, 0, 0] = g_mat[:, 1, 1] = g_mat[:, 2, 2] = 1.0
    # [r]x F = r x F
    g_mat[:, 3, 1], g_mat[:, 3, 2] = -r_b[:, 2], r_b[:, 1]
    g_mat[:, 4, 0], g_mat[:, 4, 2] = r_b[:, 2], -r_b[:, 0]
    g_mat[:, 5, 0], g_mat[:, 5, 1] = -r_b[:, 1], r_b[:, 0]
    chol = np.linalg.cholesky(s_mat)  # S = L L^T
    lg = np.linalg.solve(chol, g_mat)  # L^-1 G  (N, 6, 3)
    a_mat = np.einsum("nji,njk->nik", lg, lg)
    a_inv = np.linalg.inv(a_mat)
    # WLS force g = A^-1 (L^-1 G)^T L^-1 w_k ; whitened residual r = (I - Q) L^-1 w_k
    proj = np.einsum("nij,nkj->nik", a_inv, lg)  # (N, 3, 6): A^-1 (L^-1 G)^T
    q_mat = np.eye(6)[None] - np.einsum("nij,njk->nik", lg, proj)  # (N, 6, 6)
    lam, q_eig = np.linalg.eigh(a_mat)
    top = np.einsum("nji,njk->nik", q_eig, proj)  # Q^T g = Q^T proj @ L^-1 w_k
    bottom = q_mat
    lw = np.linalg.solve(chol, wo)  # L^-1 W_-k (N, 6, m-1)
    lwe = np.linalg.solve(chol, w[:, :, None])[:, :, 0]  # L^-1 w_ext
    # w_k = -(w_ext + W_-k tau_o)  ->  L^-1 w_k = -(lwe + lw tau_o)
    op = np.concatenate([top, bottom], axis=1)  # (N, 9, 6)
    k_mat = -np.einsum("nij,njk->nik", op, lw)
    c_vec = -np.einsum("nij,nj->ni", op, lwe)
    ev = np.linalg.eigvalsh(s_mat)
    with np.errstate(divide="ignore"):
        cond = ev[:, -1] / ev[:, 0]
    return _Prepared(
        k=k,
        others=others,
        K=k_mat,
        c=c_vec,
        lam=lam,
        Q=q_eig,
        Ainv=a_inv,
        a=a_pt,
        b=b_pt,
        length=st.lengths[:, k].copy(),
        cond=cond,
    )


def _vec3(v: np.ndarray) -> tuple:
    """(..., 3) array -> 3-tuple of components."""
    return (v[..., 0], v[..., 1], v[..., 2])


def _mat3(v: np.ndarray) -> tuple:
    """(..., 3, 3) array -> nested 3-tuples of components."""
    return tuple(tuple(v[..., i, j] for j in range(3)) for i in range(3))


# ---------------------------------------------------------------------- estimate
@dataclass(frozen=True, eq=False)
class ContactEstimate:
    """Estimated contact on one cable at N samples.

    Attributes:
        cable: the cable, numbered 1..m.
        x: contact fraction from the exit point A (0) to the anchor B (1), (N,) [-].
        f: contact (hand) force magnitude, (N,) [N].
        cov: covariance of (x, f), (N, 2, 2) [-, N]: the Cramer-Rao bound at the estimate.
        tension: maximum-likelihood tension of the cable, |F|, (N,) [N].
        force: force of cable k on the platform (along B -> C), (N, 3) [N].
        contact_point: C in the base frame, (N, 3) [m].
        excess: path length minus the straight length |A B|, (N,) [m].
        length_std: std of the path length used, (N,) [m].
        chi2: weighted residual of the 7 force/moment/tension equations, (N,) [-];
            chi^2 with ``dof`` degrees of freedom when the model holds.
        dof: degrees of freedom of chi2 (6 wrench rows + 1 tension - 3 force components).
        chi2_limit: the quantile of chi^2 above which a sample is flagged inconsistent.
        cond: condition number of the wrench covariance S = W_-k Sigma W_-k^T, (N,).
        min_other_tension: the lowest measured tension of the other cables, (N,) [N]
            (the slack flag tests every cable, the touched one included).
        flags: (N,) int, bitwise OR of :data:`FLAG_BITS`; 0 means confident.
        z: the number of standard deviations used by the flags.
        x_tol, f_tol: half-widths [-], [N] within which a confident estimate must lie.
    """

    cable: int
    x: np.ndarray
    f: np.ndarray
    cov: np.ndarray
    tension: np.ndarray
    force: np.ndarray
    contact_point: np.ndarray
    excess: np.ndarray
    length_std: np.ndarray
    chi2: np.ndarray
    dof: int
    chi2_limit: float
    cond: np.ndarray
    min_other_tension: np.ndarray
    flags: np.ndarray
    z: float
    x_tol: float
    f_tol: float

    @property
    def std_x(self) -> np.ndarray:
        """Standard deviation of x, (N,) [-]."""
        return np.sqrt(self.cov[:, 0, 0])

    @property
    def std_f(self) -> np.ndarray:
        """Standard deviation of f, (N,) [N]."""
        return np.sqrt(self.cov[:, 1, 1])

    @property
    def observable(self) -> np.ndarray:
        """(N,) bool: the data define one contact point (finite, on the cable, with a
        measurable bend)."""
        return (self.flags & _UNOBSERVABLE) == 0

    @property
    def confident(self) -> np.ndarray:
        """(N,) bool: observable, consistent, no slack cable, and z std within x_tol and
        f_tol."""
        return self.flags == 0

    def reasons(self, i: int = 0) -> list[str]:
        """The flags of sample i in words."""
        return [text for bit, text in FLAG_BITS.items() if int(self.flags[i]) & bit]

    def __len__(self) -> int:
        return int(self.x.shape[0])


def _as_samples(value: Any, m: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected numbers [{m} per sample], got {value!r}") from err
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != m:
        raise InputError(f"{name}: expected shape ({m},) or (N, {m}), got {np.shape(value)}")
    return arr


def _tolerances(robot: Robot, x_tol: float, f_tol: float | None, z: float) -> tuple[float, ...]:

    if f_tol is None:
        f_tol = 0.25 * admissible_force(cable_diameter=robot.cable.diameter)
    for name, v in (("x_tol", x_tol), ("f_tol", f_tol), ("z", z)):
        if not (
            isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0
        ):
            raise InputError(f"{name} must be a finite number > 0, got {v!r}")
    return float(x_tol), float(f_tol), float(z)


def estimate_contact(
    robot: Robot,
    pose: Any,
    tau_measured: Any,
    cable_lengths: Any,
    cable: int,
    *,
    w_ext: Any = None,
    noise: SensorNoise | None = None,
    x_tol: float = 0.1,
    f_tol: float | None = None,
    z: float = 4.0,
    chi2_p: float = 0.999,
    model_error: ModelError | None = None,
    tare_tension: Any = None,
) -> ContactEstimate:
    """Estimate the position x and force f of a contact on cable ``cable`` (module doc).

    Args:
        robot: the robot.
        pose: platform pose(s), (6,) or (N, 6) [m, rad], held quasi-statically.
        tau_measured: measured tensions, (m,) or (N, m) [N].
        cable_lengths: path lengths A_i -> B_i of the cables (around the hand for the
            touched one), (m,) or (N, m) [m]; see :func:`path_length_from_encoder`. Only
            the touched cable's entry is used.
        cable: the touched cable, numbered 1..m.
        w_ext: total external wrench without the cables [N, N m], (6,) or (N, 6);
            default gravity.
        noise: sensor noise (default :meth:`SensorNoise.for_robot`).
        x_tol: a confident estimate has z std(x) <= x_tol [-].
        f_tol: a confident estimate has z std(f) <= f_tol [N]; default f_adm / 4.
        z: standard deviations for the flags (excess, slack floor, tolerances). The
            default 4, not 3: the covariance is the bound AT THE ESTIMATE, and where the
            bound falls steeply along the cable (towards the anchor) a noisy estimate
            that lands on the favourable side reports too small a spread. With z = 3,
            61 of 72,709 confident estimates were off by more than the tolerances in a
            490,000-draw campaign over ordinary and degenerate cases; with z = 4, 0 of
            49,575 (docs/collision.md).
        chi2_p: probability of the chi^2 consistency test.
        model_error: the model errors the covariance carries (default
            :class:`ModelError`: ES +/-30 %, 5 % on the tension equality);
            ``ModelError.none()`` gives the sensor-noise bound alone.
        tare_tension: the touched cable's tension [N] at which the path lengths were
            tared (scalar or (N,)); None: not tared, the whole elastic stretch carries
            the ES error.

    Returns:
        :class:`ContactEstimate` with N samples.
    """
    m = robot.m
    k = _check_cable(cable, m)
    x_tol, f_tol, z = _tolerances(robot, x_tol, f_tol, z)
    if not 0.0 < chi2_p < 1.0:
        raise InputError(f"chi2_p must be in (0, 1), got {chi2_p!r}")
    noise = SensorNoise.for_robot(robot) if noise is None else noise
    me = _model_error(model_error)
    tare = _tare(tare_tension)
    sig = noise.tension_stds(m)
    poses = as_poses(pose, name="pose")
    n = poses.shape[0]
    tau = _as_samples(tau_measured, m, "tau_measured")
    lengths = _as_samples(cable_lengths, m, "cable_lengths")
    n = max(n, tau.shape[0], lengths.shape[0])
    for name, arr in (("pose", poses), ("tau_measured", tau), ("cable_lengths", lengths)):
        if arr.shape[0] not in (1, n):
            raise InputError(f"{name}: {arr.shape[0]} samples, expected 1 or {n}")
    prep = _prepare(robot, poses, k, w_ext, sig)
    idx = np.zeros(n, dtype=int) if poses.shape[0] == 1 else np.arange(n)
    tau = np.broadcast_to(tau, (n, m))
    lengths = np.broadcast_to(lengths, (n, m))
    y = np.einsum("nij,nj->ni", prep.K[idx], tau[:, prep.others]) + prep.c[idx]
    res = _finish(
        prep,
        idx,
        y,
        tau[:, k],
        lengths[:, k],
        tau,
        sig,
        noise,
        robot.t_min,
        x_tol,
        f_tol,
        z,
        _chi2_quantile(chi2_p, 4),
        me,
        tare,
    )
    return ContactEstimate(cable=k + 1, **res)


def _finish(
    prep, idx, y, tau_k, length, tau_all, sig, noise, t_min, x_tol, f_tol, z, chi2_lim, me, tare
):
    """The batch path: (N,) arrays through the component-wise algebra."""
    k = prep.k
    with np.errstate(all="ignore"):
        gh = (y[:, 0], y[:, 1], y[:, 2])
        chi0 = np.sum(y[:, 3:] ** 2, axis=1)
        var_k = sig[k] ** 2 + me.tension_var(tau_k)
        ainv = _mat3(prep.Ainv[idx])
        lam = _vec3(prep.lam[idx])
        fh, fn, cost = _solve_force(gh, lam, tau_k, var_k)
        f_vec = _matvec(_mat3(prep.Q[idx]), fh)
        u = _scale(f_vec, 1.0 / fn)
        au = _matvec(ainv, u)
        den = var_k + _dot(u, au)
        a_pt, b_pt = _vec3(prep.a[idx]), _vec3(prep.b[idx])
        x, f, c, s, dx_dF, dx_dl, df_dF, df_dl = _geometry(fn, u, length, a_pt, b_pt)
        cf = _rank_one_down(ainv, au, den)
        var_l = noise.length_std(length, sig[k]) ** 2 + me.length_var(length, tau_k, tare, noise.es)
        sig_l = np.sqrt(var_l)
        vxx, vxf, vff = _covariance(cf, var_l, dx_dF, dx_dl, df_dF, df_dl)
        cov = np.stack([np.stack([vxx, vxf], -1), np.stack([vxf, vff], -1)], -2)
        # the consistency test stays the sensor noise's: the tension misfit weighed by
        # sigma_k^2, not by the model error's wider variance (docs/collision.md#model-error)
        chi2 = cost + (fn - tau_k) ** 2 * (1.0 / sig[k] ** 2 - 1.0 / var_k) + chi0
        excess = length - prep.length[idx]
        min_o = np.min(tau_all[:, prep.others], axis=1)
        flags = _flags(
            excess, sig_l, s, length, x, f, vxx, vff, chi2, chi2_lim,
            np.min(tau_all - t_min - z * sig, axis=1), x_tol, f_tol, z,
        )  # fmt: skip
        nonfinite = ~np.all(np.isfinite(tau_all), axis=1)
    flags = np.where(nonfinite, flags | FLAG_NONFINITE, flags)
    return {
        "x": np.asarray(x, float),
        "f": np.asarray(f, float),
        "cov": cov,
        "tension": np.asarray(fn, float),
        "force": np.stack(f_vec, -1),
        "contact_point": np.stack(c, -1),
        "excess": excess,
        "length_std": np.broadcast_to(sig_l, excess.shape).copy(),
        "chi2": chi2,
        "dof": 4,
        "chi2_limit": chi2_lim,
        "cond": prep.cond[idx],
        "min_other_tension": min_o,
        "flags": flags,
        "z": z,
        "x_tol": x_tol,
        "f_tol": f_tol,
    }


def _flags(excess, sig_l, s, length, x, f, vxx, vff, chi2, chi2_lim, slack_margin, x_tol, f_tol, z):
    """Flag bits; works on floats and on (N,) arrays (NaN compares False -> flagged)."""
    np_mode = isinstance(excess, np.ndarray)
    b = np.asarray if np_mode else bool

    def bit(ok, value):
        ok = b(ok)
        return np.where(ok, 0, value) if np_mode else (0 if ok else value)

    out = bit(excess > z * sig_l, FLAG_SMALL_EXCESS)
    geo_ok = (s > 0) & (s < length) & (x > 0) & (x < 1) & (f >= 0)
    out = out | bit(geo_ok, FLAG_GEOMETRY)
    out = out | bit(chi2 <= chi2_lim, FLAG_INCONSISTENT)
    out = out | bit(slack_margin >= 0, FLAG_SLACK)
    out = out | bit(z * z * vxx <= x_tol * x_tol, FLAG_UNCERTAIN_X)
    out = out | bit(z * z * vff <= f_tol * f_tol, FLAG_UNCERTAIN_F)
    return out


# ------------------------------------------------------------ the forward contact
@dataclass(frozen=True, eq=False)
class ContactState:
    """A true contact on cable k at one pose, on a rigid (held) platform.

    Arrays have the broadcast shape S of (x, f).

    Attributes:
        cable: the cable, numbered 1..m.
        x: contact fraction [-]; f: contact force magnitude [N].
        tau: the cable tensions with the contact, S + (m,) [N].
        tau0: the tensions before the contact, (m,) [N].
        force: force of the touched cable on the platform, S + (3,) [N].
        contact_point: C, S + (3,) [m].
        path_length: |A C| + |C B| of the touched cable, S [m].
        lengths: the path lengths of all cables, S + (m,) [m] (straight ones: |A_i B_i|).
        es: the stiffness product used [N].
    """

    cable: int
    x: np.ndarray
    f: np.ndarray
    tau: np.ndarray
    tau0: np.ndarray
    force: np.ndarray
    contact_point: np.ndarray
    path_length: np.ndarray
    lengths: np.ndarray
    es: float


def contact_state(
    robot: Robot,
    pose: Any,
    cable: int,
    x: Any,
    f: Any,
    *,
    tau0: Any = None,
    es: float | None = None,
    push_angle: float = 0.0,
    w_ext: Any = None,
) -> ContactState:
    """The forward model: tensions and path length with a hand on cable k (rigid platform).

    * Cable k: the exact contact model of :mod:`cdpr_ws.collision` (two straight
      segments, frictionless, Hooke on the path length relative to the straight length
      at tau0_k): the deflection delta = l deflection_exact(tau0_k / ES, f / ES, x) and
      tau_k = tau0_k + delta_tau_exact(tau0_k, f, ES, x). The hand pushes at
      C = A + x (B - A) + delta n, with n normal to the cable: the horizontal normal
      n_h = normalise((B - A) x e_z), turned by ``push_angle`` about B - A.
    * The platform is held at the pose; the other cables take the smallest change (least
      squares) that restores its equilibrium, which is the limit of stiff cables of equal
      stiffness: dtau_-k = -pinv(W_-k) (tau_k w'_k - tau0_k w_k).

    Args:
        robot: the robot.
        pose: (6,) [m, rad].
        cable: the cable, 1..m.
        x: where the hand touches, a fraction of the cable's length from its exit point,
            in (0, 1).
        f: the contact force [N], >= 0.
        tau0: tensions before the contact (m,) [N]; default the tension distribution
            (:func:`cdpr_ws.tension.solve_tensions`) at the pose.
        es: stiffness product [N]; default robot.cable.es_calibrated, the stiffness the
            collision thresholds use (625 N on CRAFT: it reproduces the tension rises the
            robot shows; with the axial 1e4 N and a held platform, a 10 N push raises
            the touched tension by about 40 N and slackens other cables).
        push_angle: direction of the push about the cable axis [rad].
        w_ext: external wrench [N, N m]; default gravity.
    """

    m = robot.m
    k = _check_cable(cable, m)
    poses = as_poses(pose, name="pose")
    if poses.shape[0] != 1:
        raise InputError(f"contact_state: one pose (6,), got {poses.shape[0]}")
    es = float(robot.cable.es_calibrated if es is None else es)
    st = get_model(robot).statics(poses)
    W, lengths, u_all = st.W[0], st.lengths[0], st.u[0]
    if tau0 is None:
        res = solve_tensions(robot, poses, w_ext=w_ext)
        if not res.found[0]:
            raise InputError(f"contact_state: pose {poses[0].tolist()} is outside the SFW")
        tau0 = res.tau[0]
    tau0 = np.asarray(tau0, dtype=float)
    if tau0.shape != (m,):
        raise InputError(f"tau0: expected ({m},) tensions [N], got shape {tau0.shape}")
    x, f = np.broadcast_arrays(np.asarray(x, float), np.asarray(f, float))
    shape = x.shape
    a_pt = robot.a[k]
    length = lengths[k]
    b_pt = a_pt - length * u_all[k]
    axis = -u_all[k]  # A -> B
    nh = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(nh) < 1e-9:
        nh = np.cross(axis, [1.0, 0.0, 0.0])
    nh = nh / np.linalg.norm(nh)
    nv = np.cross(axis, nh)
    n_dir = math.cos(push_angle) * nh + math.sin(push_angle) * nv
    d = deflection_exact(tau0[k] / es, f / es, x)
    tau_k = tau0[k] + delta_tau_exact(tau0[k], f, es, x)
    c = a_pt + (x[..., None] * (b_pt - a_pt)) + (d * length)[..., None] * n_dir
    cb = c - b_pt
    u_bc = cb / np.linalg.norm(cb, axis=-1, keepdims=True)
    force = tau_k[..., None] * u_bc
    path = np.linalg.norm(a_pt - c, axis=-1) + np.linalg.norm(cb, axis=-1)
    r_b = b_pt - poses[0, :3]
    wk_new = np.concatenate([force, np.cross(r_b, force)], axis=-1)  # S + (6,)
    others = [i for i in range(m) if i != k]
    delta = wk_new - tau0[k] * W[:, k]
    dtau = -np.einsum("ij,...j->...i", np.linalg.pinv(W[:, others]), delta)
    tau = np.broadcast_to(tau0, (*shape, m)).copy()
    tau[..., others] += dtau
    tau[..., k] = tau_k
    all_lengths = np.broadcast_to(lengths, (*shape, m)).copy()
    all_lengths[..., k] = path
    return ContactState(
        cable=k + 1,
        x=x,
        f=f,
        tau=tau,
        tau0=tau0,
        force=force,
        contact_point=c,
        path_length=path,
        lengths=all_lengths,
        es=es,
    )


@dataclass(frozen=True, eq=False)
class ContactCrb:
    """The Cramer-Rao bound on (x, f) at true contacts; arrays of shape S.

    Attributes:
        state: the true contacts (:class:`ContactState`).
        cov: covariance bound of (x, f), S + (2, 2) [-, N].
        n_samples: number of independent samples averaged.
    """

    state: ContactState
    cov: np.ndarray
    n_samples: int

    @property
    def std_x(self) -> np.ndarray:
        """Bound on std(x) [-]."""
        return np.sqrt(self.cov[..., 0, 0])

    @property
    def std_f(self) -> np.ndarray:
        """Bound on std(f) [N]."""
        return np.sqrt(self.cov[..., 1, 1])


def contact_crb(
    robot: Robot,
    pose: Any,
    cable: int,
    x: Any,
    f: Any,
    *,
    noise: SensorNoise | None = None,
    n_samples: int = 1,
    tau0: Any = None,
    es: float | None = None,
    push_angle: float = 0.0,
    w_ext: Any = None,
) -> ContactCrb:
    """Cramer-Rao bound on the contact fraction x and force f (docs/collision.md).

    The measurements are the m tensions (std sigma_i) and the touched cable's path length
    (std sigma_L, :meth:`SensorNoise.length_std`); the parameters are the force F of
    cable k on the platform and the path length. The Fisher information of F is
    A + u u^T / sigma_k^2 (module docstring), so the bound on (x, f) is
    J diag((A + u u^T / sigma_k^2)^-1, sigma_L^2) J^T, J = d(x, f)/d(F, L), at the true
    contact (:func:`contact_state`). With ``n_samples`` independent samples averaged it is
    divided by n (the encoder quantisation of a static length excepted).

    Args: as :func:`contact_state`, plus the noise and the number of samples.
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
        raise InputError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    if n_samples < 1:
        raise InputError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    state = contact_state(
        robot, pose, cable, x, f, tau0=tau0, es=es, push_angle=push_angle, w_ext=w_ext
    )
    noise = SensorNoise.for_robot(robot) if noise is None else noise
    noise = noise.averaged(int(n_samples))
    sig = noise.tension_stds(robot.m)
    k = state.cable - 1
    prep = _prepare(robot, as_poses(pose), k, w_ext, sig)
    shape = state.x.shape
    fv = state.force.reshape(-1, 3)
    fn = np.linalg.norm(fv, axis=1)
    u = _vec3(fv / fn[:, None])
    length = state.path_length.reshape(-1)
    ainv = _mat3(prep.Ainv[0])
    au = _matvec(ainv, u)
    den = sig[k] ** 2 + _dot(u, au)
    cf = _rank_one_down(ainv, au, den)
    _, _, _, _, dx_dF, dx_dl, df_dF, df_dl = _geometry(
        fn, u, length, _vec3(prep.a[0]), _vec3(prep.b[0])
    )
    sig_l = noise.length_std(length, sig[k])
    vxx, vxf, vff = _covariance(cf, sig_l**2, dx_dF, dx_dl, df_dF, df_dl)
    cov = np.stack([np.stack([vxx, vxf], -1), np.stack([vxf, vff], -1)], -2)
    return ContactCrb(state=state, cov=cov.reshape(*shape, 2, 2), n_samples=int(n_samples))


# ------------------------------------------------------------------ streaming
class LocaliserStep(tuple):
    """One streaming estimate: a tuple (x, f, std_x, std_f, cov_xf, tension, chi2, flags).

    Units: x [-], f [N], std_x [-], std_f [N], cov_xf [N], tension [N], chi2 [-]; flags
    as :data:`FLAG_BITS` (0: confident).
    """

    __slots__ = ()
    _fields = ("x", "f", "std_x", "std_f", "cov_xf", "tension", "chi2", "flags")

    x = property(lambda self: self[0], doc="contact fraction [-]")
    f = property(lambda self: self[1], doc="contact force [N]")
    std_x = property(lambda self: self[2], doc="std of x [-]")
    std_f = property(lambda self: self[3], doc="std of f [N]")
    cov_xf = property(lambda self: self[4], doc="covariance of x and f [N]")
    tension = property(lambda self: self[5], doc="ML tension of the cable [N]")
    chi2 = property(lambda self: self[6], doc="consistency statistic [-]")
    flags = property(lambda self: self[7], doc="flag bits (0: confident)")

    @property
    def confident(self) -> bool:
        """No flag raised."""
        return self[7] == 0

    @property
    def observable(self) -> bool:
        """The data define one contact point."""
        return (self[7] & _UNOBSERVABLE) == 0


class ContactLocaliser:
    """Streaming :func:`estimate_contact` for a 1 kHz loop: one pose, one cable.

    Everything that depends only on the pose and the cable (the whitened wrench
    covariance, the weighted least-squares operator, the anchor points) is computed in
    the constructor; :meth:`update` then costs one (9 x m) matrix-vector product and a
    few hundred float operations (docs/benchmarks.md). Build a new localiser when the
    pose changes (tens of microseconds to milliseconds, outside the hard real-time path).

    Args: as :func:`estimate_contact` (one pose), plus ``tau_ref``: tensions (m,) [N]
    whose wrench defines the external wrench, w_ext = -W(pose) tau_ref (the controller's
    feed-forward tensions: gravity and the desired motion's inertia, as the model sees
    them); overrides ``w_ext``.
    """

    def __init__(
        self,
        robot: Robot,
        pose: Any,
        cable: int,
        *,
        w_ext: Any = None,
        noise: SensorNoise | None = None,
        x_tol: float = 0.1,
        f_tol: float | None = None,
        z: float = 4.0,
        chi2_p: float = 0.999,
        tau_ref: Any = None,
        model_error: ModelError | None = None,
        tare_tension: float | None = None,
    ) -> None:
        m = robot.m
        self.robot = robot
        self.k = _check_cable(cable, m)
        self.cable = self.k + 1
        self.x_tol, self.f_tol, self.z = _tolerances(robot, x_tol, f_tol, z)
        if not 0.0 < chi2_p < 1.0:
            raise InputError(f"chi2_p must be in (0, 1), got {chi2_p!r}")
        self.noise = SensorNoise.for_robot(robot) if noise is None else noise
        self.model_error = me = _model_error(model_error)
        tare = _tare(tare_tension)
        if not isinstance(tare, float):
            raise InputError(f"tare_tension: one tension [N], got {tare_tension!r}")
        self.tare_tension = tare
        self._me = me
        sig = self.noise.tension_stds(m)
        poses = as_poses(pose, name="pose")
        if poses.shape[0] != 1:
            raise InputError(f"ContactLocaliser: one pose (6,), got {poses.shape[0]}")
        self.pose = poses[0].copy()
        if tau_ref is not None:
            tau_ref = np.asarray(tau_ref, dtype=float)
            if tau_ref.shape != (m,) or not np.all(np.isfinite(tau_ref)):
                raise InputError(f"tau_ref: expected {m} finite tensions [N], got {tau_ref!r}")
        prep = _prepare(robot, poses, self.k, w_ext, sig, tau_ref)
        self.straight_length = float(prep.length[0])
        k_full = np.zeros((9, m))
        k_full[:, prep.others] = prep.K[0]
        self._K = k_full
        self._c = prep.c[0].copy()
        self._ainv = tuple(tuple(float(v) for v in row) for row in prep.Ainv[0])
        self._lam = tuple(float(v) for v in prep.lam[0])
        self._q = tuple(tuple(float(v) for v in row) for row in prep.Q[0])
        self._a = tuple(float(v) for v in prep.a[0])
        self._b = tuple(float(v) for v in prep.b[0])
        self._var_k = float(sig[self.k] ** 2)
        self._sig_k = float(sig[self.k])
        self._floor = (robot.t_min + self.z * sig).tolist()
        self._chi2_lim = _chi2_quantile(chi2_p, 4)
        self.cond = float(prep.cond[0])

    def _solve_force(self, g0: float, g1: float, g2: float, tau_k: float, var_k: float):
        """:func:`_solve_force` for floats, stopping once the Newton step is negligible."""
        l0, l1, l2 = self._lam
        lo, hi, mu = -l0, 1.0 / var_k, 0.0
        for _ in range(MU_STEPS):
            d0, d1, d2 = l0 + mu, l1 + mu, l2 + mu
            f0, f1, f2 = l0 * g0 / d0, l1 * g1 / d1, l2 * g2 / d2
            n2 = f0 * f0 + f1 * f1 + f2 * f2
            n = n2**0.5
            phi = mu * var_k - 1.0 + tau_k / n
            if phi == 0.0:
                break
            if phi < 0.0:
                lo = mu
            else:
                hi = mu
            dphi = var_k + tau_k * (f0 * f0 / d0 + f1 * f1 / d1 + f2 * f2 / d2) / (n2 * n)
            new = mu - phi / dphi
            if new <= lo:
                new = 0.5 * (mu + lo)
            elif new >= hi:
                new = 0.5 * (mu + hi)
            step = new - mu
            mu = new
            if abs(step) <= 1e-16 * (abs(mu) + l0):
                break
        f0, f1, f2 = l0 * g0 / (l0 + mu), l1 * g1 / (l1 + mu), l2 * g2 / (l2 + mu)
        n = (f0 * f0 + f1 * f1 + f2 * f2) ** 0.5
        cost = mu * mu * (f0 * f0 / l0 + f1 * f1 / l1 + f2 * f2 / l2) + (n - tau_k) ** 2 / var_k
        return (f0, f1, f2), n, cost

    def update(self, tau: np.ndarray, lengths: np.ndarray) -> LocaliserStep:
        """One estimate from the measured tensions (m,) [N] and path lengths (m,) [m]."""
        tl = tau.tolist()
        length = float(lengths[self.k])
        tau_k = tl[self.k]
        y = (self._K @ tau + self._c).tolist()
        z = self.z
        try:
            chi0 = sum(v * v for v in y[3:])
            var_k = self._var_k + self._me.tension_var(tau_k)
            fh, fn, cost = self._solve_force(y[0], y[1], y[2], tau_k, var_k)
            f0, f1, f2 = _matvec(self._q, fh)
            u = (f0 / fn, f1 / fn, f2 / fn)
            au = _matvec(self._ainv, u)
            den = var_k + _dot(u, au)
            x, f, _, s, dx_dF, dx_dl, df_dF, df_dl = _geometry(fn, u, length, self._a, self._b)
            cf = _rank_one_down(self._ainv, au, den)
            elastic = length * self._sig_k / self.noise.es
            var_l = self.noise.encoder_step**2 / 12.0 + elastic * elastic
            var_l += self._me.length_var(length, tau_k, self.tare_tension, self.noise.es)
            vxx, vxf, vff = _covariance(cf, var_l, dx_dF, dx_dl, df_dF, df_dl)
            chi2 = cost + (fn - tau_k) ** 2 * (1.0 / self._var_k - 1.0 / var_k) + chi0
            slack = min(t - fl for t, fl in zip(tl, self._floor, strict=True))
            flags = _flags(
                length - self.straight_length, var_l**0.5, s, length, x, f, vxx, vff,
                chi2, self._chi2_lim, slack, self.x_tol, self.f_tol, z,
            )  # fmt: skip
            if not all(map(math.isfinite, tl)) or isinstance(x, complex):
                flags |= FLAG_NONFINITE
            return LocaliserStep((x, f, abs(vxx) ** 0.5, abs(vff) ** 0.5, vxf, fn, chi2, flags))
        except (ZeroDivisionError, OverflowError, TypeError):
            nan = math.nan
            return LocaliserStep(
                (nan, nan, nan, nan, nan, nan, nan, FLAG_NONFINITE | FLAG_GEOMETRY)
            )


# ------------------------------------------------------------------ the detector
_OTHERS: dict[tuple[int, int], np.ndarray] = {}
_DETECTOR_BITS = ~FLAG_INCONSISTENT  # the detector tests chi^2 against its own limit


def fk_cols(k: int, m: int) -> np.ndarray:
    """The indices of the cables other than k (cached)."""
    key = (k, m)
    cols = _OTHERS.get(key)
    if cols is None:
        cols = _OTHERS[key] = np.array([i for i in range(m) if i != k])
    return cols


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (cdpr_ws.rotation), for floats, on the hot path."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class LocalisedSpec:
    """Settings of the ``localised`` detector mode (docs/detection.md#localised).

    Attributes:
        candidate: a candidate opens on cable k when the band detector's decision value
            (the ``tolerant`` innovation) exceeds this fraction of its band dtau_adm,
            in (0, 1]: the estimate is then running before the band rule can fire.
        window: samples averaged by the estimate (>= 1); a candidate's estimate is not
            confident before the window holds this many samples.
        z: standard deviations of the force bound f_hat + z std(f) and of the
            confidence tests.
        x_tol: a confident estimate has z std(x) <= x_tol [-].
        f_tol: a confident estimate has z std(f) <= f_tol [N]; None: f_adm / 4.
        tension_std: std of one tension sample [N] (default the paper's +/-2 N read as a
            uniform distribution, 1.155 N).
        repose: the localiser of a cable is rebuilt when the desired pose has moved more
            than this since it was built [m] (and [rad] for the orientation).
        tare_time: time constant of the path-length tare (the encoder's path length
            minus the model's straight length), frozen while any cable's innovation is
            above half the candidate level [s].
        chi2_max: a confident estimate has chi^2 <= chi2_max, in place of the
            estimator's 0.999 quantile (18.5): the closed-loop platform is not static
            (a contact sets it rocking, some 2 mrad at 3 Hz on CRAFT) and the statics
            misfit by up to chi^2 ~ 150 with the model's own plant (no mismatch) and a
            known contact (docs/detection.md#localised); an inconsistency larger than
            this still withholds confidence.
        f_floor: the force bound uses max(std(f), f_floor) [N]: the closed-loop
            estimate wanders with the platform's rocking beyond its sensor-noise bound.
        exponent: p of the carried bound: at a fixed contact point the hand force grows
            at most as (tension rise ratio)^p (the exact contact model: the rise grows at
            least as f^0.745 over 0.5-40 N, tau0 5-60 N, ES 625-1e4 N, x 0.5-0.97, so
            p = 1/0.745 = 1.34 would do; 1.5 is used).
        model_error: the model errors the estimate's covariance carries (None: the
            default :class:`ModelError`); the path lengths are tared at the pre-contact
            tensions, so the ES error enters through the tension rise since then.
    """

    candidate: float = 0.5
    window: int = 64
    z: float = 4.0
    x_tol: float = 0.3
    f_tol: float | None = None
    tension_std: float = PAPER_TENSION_STD
    repose: float = 0.002
    tare_time: float = 1.0
    chi2_max: float = 300.0
    f_floor: float = 1.0
    exponent: float = 1.5
    model_error: ModelError | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "model_error", _model_error(self.model_error))
        if not (isinstance(self.candidate, (int, float)) and 0.0 < self.candidate <= 1.0):
            raise InputError(f"localised: candidate must be in (0, 1], got {self.candidate!r}")
        w = self.window
        if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1:
            raise InputError(f"localised: window must be an integer >= 1, got {w!r}")
        names = ("z", "x_tol", "tension_std", "repose", "tare_time", "chi2_max", "exponent")
        for name in names:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"localised: {name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.f_floor, (int, float)) and 0 <= self.f_floor < math.inf):
            raise InputError(f"localised: f_floor must be a force >= 0 [N], got {self.f_floor!r}")
        if self.f_tol is not None and not (math.isfinite(self.f_tol) and self.f_tol > 0):
            raise InputError(f"localised: f_tol must be a finite force > 0 [N], got {self.f_tol!r}")


@dataclass(frozen=True, eq=False)
class LocalisedTrace:
    """An offline run of a :class:`LocalisedDetector` (:meth:`LocalisedDetector.run`).

    Attributes:
        t: (T,) [s].
        flags: latched flags (T, m).
        fire: the rule's decision at each sample, unlatched (T, m).
        band_fire: the band rule's decision (T, m).
        candidate: a candidate was open (T, m).
        confident: the estimate was confident (T, m) (False where none was made).
        f_hat, std_f, x_hat, std_x: the estimate (T, m) [N], [-] (NaN where none).
        bits: the estimate's flag bits (T, m) (:data:`FLAG_BITS`; -1 where none).
        t_detect: first flag per cable (m,) [s], NaN if none; t_col: the first of them.
    """

    t: np.ndarray
    flags: np.ndarray
    fire: np.ndarray
    band_fire: np.ndarray
    candidate: np.ndarray
    confident: np.ndarray
    f_hat: np.ndarray
    std_f: np.ndarray
    x_hat: np.ndarray
    std_x: np.ndarray
    bits: np.ndarray
    t_detect: np.ndarray
    t_col: float


class LocalisedDetector:
    """The ``localised`` detector mode: the worst-case band rule, relaxed only where the
    contact's force is known (docs/detection.md#localised).

    Every period it runs the band detector (``band``: the ``tolerant`` filter with the
    thresholds of the worst contact position over the reachable band), and records the
    tension innovations tau_m - e - tau_ff (e: the band detector's model-error estimate)
    and the path-length innovations (the encoder's path length, through Hooke's law,
    minus the model's straight length |A_i B_i(x_d)|, minus a slow tare) in a sliding
    window. While cable k has a candidate (its decision value above ``candidate`` times
    the band dtau_adm) or the band rule fires on it, a :class:`ContactLocaliser` at the
    desired pose corrected by the other cables' path lengths (linearised forward
    kinematics) estimates (x, f) from the window's mean. A confident estimate gives the
    force bound B = f_hat + z max(std f, f_floor) at the window's mean tension rise r_m,
    and the largest rise it covers, r* = r_m (f_adm / B)^(1/p). Cable k is flagged when

    * the estimate is confident and B > f_adm;
    * or the band rule fires on k and its rise now exceeds r* (r* = -inf until a
      confident estimate: the band rule itself).

    A band flag on another cable j, whose own estimate is not confident, is held back
    while the best-fitting hypothesis (least chi^2) is a held cable (rise now <= r*).
    The rule is the band rule until a confident estimate exists, and a band flag is held
    back only within the rise the last confident bound covers. Flags latch until
    :meth:`reset`. Assumptions and the campaign: docs/detection.md#localised.

    Args:
        robot: the robot (model geometry).
        band: the band detector, a :class:`cdpr_ws.detection.CollisionDetector` with a
            residual filter (``tolerant``).
        winch: the controller's :class:`cdpr_ws.drive.WinchModel` (L0(q), ES, l_d).
        spec: :class:`LocalisedSpec`.
        f_adm: admissible force [N]; default the band detector's.

    Call :meth:`observe` with the desired pose and the drum angles before each
    :meth:`update` (the controller does); without them no estimate is made and the rule
    is the band rule.
    """

    def __init__(
        self,
        robot: Robot,
        band: Any,
        winch: Any,
        spec: LocalisedSpec | None = None,
        *,
        f_adm: float | None = None,
    ) -> None:
        self.robot = robot
        self.m = m = robot.m
        if getattr(band, "m", None) != m:
            raise InputError(f"localised: the band detector must have {m} cables")
        if getattr(getattr(band, "spec", None), "signal", None) != "residual":
            raise InputError("localised: the band detector needs a residual filter (tolerant)")
        self.band = band
        self.winch = winch
        self.spec = spec = LocalisedSpec() if spec is None else spec
        self.f_adm = float(band.f_adm if f_adm is None else f_adm)
        self.f_tol = 0.25 * self.f_adm if spec.f_tol is None else float(spec.f_tol)
        self.noise = SensorNoise(tension_std=spec.tension_std, es=float(winch.es)).averaged(
            int(spec.window)
        )
        self._es = float(winch.es)
        self._ld = np.asarray(winch.drum_to_exit, dtype=float)
        self._rd = np.asarray(winch.drum_radius, dtype=float)
        self._lz = np.asarray(winch.length_zero, dtype=float)
        self._a = np.asarray(robot.a, dtype=float)
        self._bt = np.asarray(robot.b, dtype=float).T.copy()  # (3, m)
        self._w = int(spec.window)
        self._gain = 1.0 - math.exp(-1.0 / (float(band.spec.fs) * spec.tare_time))
        self._zero = np.zeros(m)
        self._lengths = np.zeros(m)
        self._tau_in = np.zeros(m)
        self._lim = np.zeros(m)
        self.rebuilds = 0
        """Localisers built since construction (each costs 0.2-0.9 ms)."""
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Clear the band detector, the window, the tare, the localisers and the flags."""
        self.band.reset()
        self._clear()

    def rearm(self) -> None:
        """:meth:`reset` with the band detector's :meth:`rearm` (start from the
        measurement)."""
        getattr(self.band, "rearm", self.band.reset)()
        self._clear()

    def _clear(self) -> None:
        m, w = self.m, self._w
        self._buf_tau = np.zeros((w, m))
        self._buf_len = np.zeros((w, m))
        self._sum_tau = np.zeros(m)
        self._sum_len = np.zeros(m)
        self._i = 0
        self._count = 0
        self._tare = np.zeros(m)
        self._tared = False
        self._loc: list[ContactLocaliser | None] = [None] * m
        self._fk: list[np.ndarray | None] = [None] * m
        self._straight_now = np.full(m, np.nan)
        self._tau_ref = np.zeros((m, m))
        self._ok = np.ones(m, dtype=bool)
        self._safe = np.full(m, -math.inf)
        self._held = np.zeros(m, dtype=bool)
        self._ratio = np.zeros(m)
        self._t_col = math.nan
        self._pose: np.ndarray | None = None
        self._q: np.ndarray | None = None
        self.fire = np.zeros(m, dtype=bool)
        """The rule's unlatched decision at the last update (m,)."""
        self.candidate = np.zeros(m, dtype=bool)
        """Cables with an open candidate at the last update (m,)."""
        self.steps: list[LocaliserStep | None] = [None] * m
        """The last estimate of each cable (None: none since its candidate opened)."""
        self.confident = np.zeros(m, dtype=bool)

    def observe(self, pose: np.ndarray, q: np.ndarray) -> None:
        """The desired pose (6,) [m, rad] and the measured drum angles q (m,) [rad] of
        the coming :meth:`update` (kept by reference)."""
        self._pose = pose
        self._q = q

    @property
    def flags(self) -> np.ndarray:
        """Latched flags (m,) (copy)."""
        return np.logical_not(self._ok)

    @property
    def t_col(self) -> float:
        """First detection time [s], NaN while none."""
        return self._t_col

    def threshold_at(self, tau_ff: Any) -> np.ndarray:
        """The band rule's tau_adm = tau_ff + dtau_adm(tau_ff), (..., m) [N]: the
        admissible tension of the worst contact position (what this mode relaxes)."""
        return self.band.threshold_at(tau_ff)

    # ---------------------------------------------------------------- streaming
    def _straight(self, pose: np.ndarray) -> np.ndarray:
        """|A_i - B_i| at the pose (m,) [m] (numpy; the model's geometry)."""
        r = _rotation(float(pose[3]), float(pose[4]), float(pose[5]))
        b = (r @ self._bt).T + pose[:3]
        d = self._a - b
        return np.sqrt(np.einsum("ij,ij->i", d, d))

    def update(self, tau_measured: np.ndarray, tau_ff: np.ndarray, t: float):
        """One period: (m,) measured and feed-forward tensions [N], time [s].

        Returns the :class:`cdpr_ws.detection.DetectionStep` of this rule.
        """
        band = self.band
        band.update(tau_measured, tau_ff, t)
        below = band.below
        est = band.estimator
        e = self._zero if est is None else est.estimate
        self._e_now = e
        tc = tau_measured - e
        d_tau = tc - tau_ff
        pose, q = self._pose, self._q
        if pose is not None and q is not None:
            l0 = self._lz - self._rd * q
            self._straight_now = self._straight(pose)
            d_len = l0 * (1.0 + tc / self._es) - self._ld - self._straight_now
        else:
            d_len = np.full(self.m, np.nan)
        lim = np.multiply(band.delta_tau_adm, self.spec.candidate, out=self._lim)
        cand = np.greater(band.value, lim, out=self.candidate)
        active = np.logical_or(cand, np.logical_not(below))
        any_active = bool(active.any())
        # the tare learns only while every innovation is below half the candidate level
        quiet = not any_active and bool(np.all(band.value <= 0.5 * lim))
        if not self._tared:
            if np.all(np.isfinite(d_len)):
                self._tare[:] = d_len
                self._tared = True
        elif quiet and np.all(np.isfinite(d_len)):
            self._tare += self._gain * (d_len - self._tare)
        dl = d_len - self._tare
        i = self._i
        if self._count == self._w:
            self._sum_tau -= self._buf_tau[i]
            self._sum_len -= self._buf_len[i]
        else:
            self._count += 1
        self._buf_tau[i] = d_tau
        self._buf_len[i] = dl
        self._sum_tau += d_tau
        self._sum_len += dl
        self._i = (i + 1) % self._w
        fire = self.fire
        fire.fill(False)
        self.confident.fill(False)
        safe = self._safe
        value = band.value
        spec = self.spec
        z, floor, f_adm, inv_p = spec.z, spec.f_floor, self.f_adm, 1.0 / spec.exponent
        if any_active:
            inv_n = 1.0 / self._count
            for k in range(self.m):
                if not active[k]:
                    self.steps[k] = None
                    safe[k] = -math.inf
                    continue
                conf = self._decide(k, tau_ff, pose)
                mean = float(self._sum_tau[k]) * inv_n  # the rise the estimate is of [N]
                now = float(value[k])  # the rise now (the band's filtered innovation) [N]
                if conf and mean < 0.5 * float(lim[k]):
                    conf = False  # too small a rise to scale a bound from
                self.confident[k] = conf
                danger = False
                if conf:
                    # the force bound at the window's mean rise, carried to the rise now:
                    # f grows at most as (rise ratio)^p at a fixed contact point
                    step = self.steps[k]
                    bound = step[1] + z * max(step[3], floor)
                    danger = bound > f_adm
                    safe[k] = mean * (f_adm / bound) ** inv_p if bound > 0 else math.inf
                # the band rule, unless the rise now is one the last confident bound
                # covers; and the estimate's own verdict
                held = now <= safe[k]
                fire[k] = danger or (not below[k] and not held)
                self._held[k] = held and not danger
            # a band flag on a cable whose own estimate is not confident is explained by
            # the located contact: the best-fitting hypothesis (least chi^2), when it is
            # held (confident and bounded below f_adm, or no rise since it was)
            held = self._held
            if fire.any() and held.any():
                best, chi = -1, math.inf
                for k, step in enumerate(self.steps):
                    if step is not None and step[6] < chi:
                        best, chi = k, step[6]
                if best >= 0 and held[best]:
                    for j in np.flatnonzero(fire & ~self.confident).tolist():
                        if j != best:
                            fire[j] = False
            held.fill(False)
        else:
            for k in range(self.m):
                self.steps[k] = None
            safe.fill(-math.inf)
        np.logical_and(self._ok, np.logical_not(fire), out=self._ok)
        if math.isnan(self._t_col) and fire.any():
            self._t_col = float(t)
        return DetectionStep(np.logical_not(self._ok), self._t_col)

    def _decide(self, k: int, tau_ff: np.ndarray, pose: np.ndarray | None) -> bool:
        """The estimate of cable k from the window's mean (in :attr:`steps`); whether it
        is confident.

        The pose is the desired pose corrected by the other cables' path-length
        innovations (linearised forward kinematics, dl = -W^T dx): a hand on cable k
        moves the platform (millimetres, and some 25 mrad for 6 N on CRAFT), and the
        statics must be those of the pose the platform is at.
        """
        if pose is None or not math.isfinite(float(self._sum_len.sum())):
            self.steps[k] = None
            return False
        n = self._count
        inv_n = 1.0 / n
        loc = self._loc[k]
        if loc is None:
            corrected = pose
        else:
            fk = self._fk[k]
            corrected = pose - fk @ (self._sum_len[fk_cols(k, self.m)] * inv_n)
        if loc is None or float(np.max(np.abs(loc.pose - corrected))) > self.spec.repose:
            # the tensions the platform had before the contact, as measured: the model's
            # tau_ff plus the estimated model error (mass, ES: physical; bias: the sensor)
            ref = np.asarray(tau_ff, dtype=float) + self._e_now
            if not np.all(np.isfinite(ref)):
                self.steps[k] = None
                return False
            model = get_model(self.robot)
            st = model.statics(pose)
            w = st.W[0]
            self._fk[k] = np.linalg.pinv(w[:, fk_cols(k, self.m)].T)
            if loc is None:
                corrected = pose - self._fk[k] @ (self._sum_len[fk_cols(k, self.m)] * inv_n)
            # the external wrench at the corrected pose: the one the measured tensions held
            # at the desired pose, with the model's change of the gravity moment
            w_ext = -(w @ ref) + model.statics(corrected).w_g[0] - st.w_g[0]
            loc = ContactLocaliser(
                self.robot,
                corrected,
                k + 1,
                noise=self.noise,
                x_tol=self.spec.x_tol,
                f_tol=self.f_tol,
                z=self.spec.z,
                w_ext=w_ext,
                model_error=self.spec.model_error,
                tare_tension=float(ref[k]),
            )
            self._loc[k] = loc
            self._tau_ref[k] = ref
            self.rebuilds += 1
        tau_in = np.multiply(self._sum_tau, inv_n, out=self._tau_in)
        tau_in += self._tau_ref[k]
        self._lengths[k] = self._straight_now[k] + float(self._sum_len[k]) * inv_n
        step = loc.update(tau_in, self._lengths)
        self.steps[k] = step
        return (step[7] & _DETECTOR_BITS) == 0 and step[6] <= self.spec.chi2_max and n >= self._w

    # ---------------------------------------------------------------- offline
    def run(self, tau_measured: Any, tau_ff: Any, t: Any, poses: Any, q: Any) -> LocalisedTrace:
        """Step this detector (after :meth:`reset`) over recorded signals: (T, m)
        tensions [N], (T,) times [s], (T, 6) desired poses [m, rad], (T, m) measured drum
        angles [rad]. The same arithmetic as the loop: a causal replay."""
        tau_m = np.asarray(tau_measured, dtype=float)
        tau_ff = np.asarray(tau_ff, dtype=float)
        t = np.asarray(t, dtype=float)
        poses = np.asarray(poses, dtype=float)
        q = np.asarray(q, dtype=float)
        n, m = tau_m.shape
        if (
            m != self.m
            or tau_ff.shape != (n, m)
            or t.shape != (n,)
            or poses.shape != (n, 6)
            or q.shape != (n, m)
        ):
            raise InputError(
                f"run: expected (T, {self.m}) tensions and angles, (T,) times and (T, 6) poses, "
                f"got {tau_m.shape}, {tau_ff.shape}, {q.shape}, {t.shape}, {poses.shape}"
            )
        self.reset()
        out = {
            name: np.zeros((n, m), dtype=bool)
            for name in ("flags", "fire", "band_fire", "candidate", "confident")
        }
        est = {name: np.full((n, m), np.nan) for name in ("f_hat", "std_f", "x_hat", "std_x")}
        bits = np.full((n, m), -1, dtype=np.int64)
        for i in range(n):
            self.observe(poses[i], q[i])
            step = self.update(tau_m[i], tau_ff[i], float(t[i]))
            out["flags"][i] = step.flags
            out["fire"][i] = self.fire
            out["band_fire"][i] = np.logical_not(self.band.below)
            out["candidate"][i] = self.candidate
            out["confident"][i] = self.confident
            for k, s in enumerate(self.steps):
                if s is not None:
                    est["x_hat"][i, k], est["f_hat"][i, k] = s[0], s[1]
                    est["std_x"][i, k], est["std_f"][i, k] = s[2], s[3]
                    bits[i, k] = s[7]
        fire = out["fire"]
        any_ = fire.any(axis=0)
        t_det = np.where(any_, t[np.argmax(fire, axis=0)], np.nan)
        t_col = float(np.nanmin(t_det)) if np.any(any_) else math.nan
        return LocalisedTrace(t=t, t_detect=t_det, t_col=t_col, bits=bits, **out, **est)
