"""Cable–human collision: admissible force, tension-increase models, thresholds, ES calibration.

Paper: Rousseau, Chevallereau, Caro, Mechatronics 86 (2022), section 2 (Eq. 1–11,
Appendix A) and section 4.4. Theory, derivations and evidence: docs/collision.md.

Geometry (paper Fig. 3–4). A cable is straight between its exit point A (frame, x = 0)
and its platform anchor B (x = 1), length ``l`` [m], tension ``tau`` [N]. A contact at
the fraction ``x`` of the way from A to B pushes the contact point I sideways by
``delta_C`` [m]. Normalised quantities (paper section 2.2)::

    f_CR = f_c / ES,  tau_R = tau / ES,  dtau_R = dtau / ES,  d = delta_CR = delta_C / l

where ``ES`` [N] is the cable's Young modulus times its section (a stiffness product).
Every result here is independent of the cable length ``l``.

Two models of the tension increase ``dtau`` produced by a contact force ``f_c``:

* :func:`delta_tau_paper` — the paper's mid-point model: the cubic of Eq. 8–9, solved
  in closed form by a numerically stable rearrangement of Cardano's formula (Eq. 10),
  composed with the elongation of Eq. 7 and Hooke's law Eq. 4. Small-deflection
  approximations (Appendix A.6–A.8).
* :func:`delta_tau_exact` — the exact geometric model at any fraction ``x`` in (0, 1):
  two straight segments (Eq. 6), one uniform tension given by Hooke's law on the total
  elongation, ``tau + dtau = tau + ES (l_a + l_b - l) / l``, and the static equilibrium
  of the contact point: the contact is frictionless, so the contact force is normal to
  the cable (along the bisector of the two segments) and its magnitude is
  ``f_c = (tau + dtau) |u_a + u_b|``. At ``x = 1/2`` this is Appendix A.1 exactly,
  without A.6–A.8. Solved by a bracketed, vectorised Newton iteration; its inverse
  (:func:`contact_force_exact`) is closed form (the contact point lies on an ellipse with
  foci A and B).

For a fixed contact FORCE the tension increase is largest at the mid-point and falls
to zero towards either end of the cable, so the mid-point is the *easiest* case to
detect, not the hardest (docs/collision.md, "Where is the worst case?"). Thresholds
that must be safe over a range of contact positions therefore use the end of the range
that is farthest from the mid-point (:func:`admissible_tension_increase`).
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import CdprWarning, DataFileError, InputError
from .model import get_model

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "BODY_REGIONS",
    "CALIBRATION_COLUMNS",
    "ES_MAX",
    "ES_MIN",
    "X_MIN",
    "BodyRegion",
    "CalibrationData",
    "CalibrationResult",
    "ContactRanges",
    "admissible_force",
    "admissible_tension_increase",
    "calibrate_es",
    "contact_force_exact",
    "contact_ranges",
    "deflection_exact",
    "deflection_paper",
    "delta_tau_exact",
    "delta_tau_paper",
    "depressed_cubic_root",
    "elongation_at_deflection",
    "eq11_corrected",
    "eq11_printed",
    "read_calibration_csv",
    "tension_threshold",
    "worst_contact_fraction",
]


# --------------------------------------------------------------------- admissible force
@dataclass(frozen=True)
class BodyRegion:
    """A body region and its contact parameters.

    Attributes:
        name: identifier.
        pressure: maximum admissible quasi-static pressure [N/m^2].
        contact_length: length of cable in contact with the region [m].
        source: where the numbers come from.
    """

    name: str
    pressure: float
    contact_length: float
    source: str


# Only regions whose values can be cited. The pressure table of ISO/TS 15066 (Annex A)
# is copyrighted and not reproduced: for another region, pass its pressure explicitly.
BODY_REGIONS: dict[str, BodyRegion] = {
    "back_of_hand": BodyRegion(
        name="back_of_hand",
        pressure=190.0e4,  # 190 N/cm^2
        contact_length=0.015,
        source="Rousseau et al. 2022, section 2.1, Eq. 1-2 (from ISO/TS 15066, ref. [24])",
    ),
}


def admissible_force(
    pressure: float = 190.0e4,
    contact_length: float = 0.015,
    cable_diameter: float = 0.0007,
) -> float:
    """Maximum admissible contact force f_C^adm = p_s * (cable_diameter * contact_length).

    Paper Eq. 1–3 (uniform pressure on a rectangle one cable diameter wide). The
    defaults are the paper's back of the hand and Vectran VECT070LE cable: 190 N/cm^2,
    15 mm, 0.7 mm -> 19.95 N (the paper rounds to 20 N).

    Args:
        pressure: admissible pressure p_s [N/m^2] (190 N/cm^2 = 1.9e6 N/m^2).
        contact_length: contact length l_co [m].
        cable_diameter: cable diameter [m].

    Returns:
        f_C^adm [N].
    """
    for name, v in (
        ("pressure", pressure),
        ("contact_length", contact_length),
        ("cable_diameter", cable_diameter),
    ):
        if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise InputError(f"admissible_force: {name} must be a finite number, got {v!r}")
        if v <= 0:
            raise InputError(f"admissible_force: {name} must be > 0, got {v!r}")
    return float(pressure) * float(contact_length) * float(cable_diameter)


# ------------------------------------------------------------------ input validation
def _as_float_array(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: not a number or array of numbers: {value!r}") from err
    return arr


def _check_nonneg(arr: np.ndarray, name: str) -> None:
    bad = arr < 0  # NaN compares False: NaN propagates to the result
    if np.any(bad):
        raise InputError(f"{name} must be >= 0, got {arr[bad].flat[0]!r}")
    if np.any(np.isinf(arr)):
        raise InputError(f"{name} must be finite, got inf")


def _check_es(es: Any) -> np.ndarray:
    arr = _as_float_array(es, "ES")
    if np.any(~np.isfinite(arr)) or np.any(arr <= 0):
        bad = arr[~(np.isfinite(arr) & (arr > 0))].flat[0]
        raise InputError(f"ES must be a finite stiffness product > 0 [N], got {bad!r}")
    return arr


def _check_fraction(x: Any, name: str = "x") -> np.ndarray:
    arr = _as_float_array(x, name)
    ok = np.isnan(arr) | ((arr > 0) & (arr < 1))
    if not np.all(ok):
        raise InputError(
            f"{name}: contact fraction must be in the open interval (0, 1), "
            f"got {arr[~ok].flat[0]!r}"
        )
    return arr


# -------------------------------------------------------------- the paper's mid-point
def depressed_cubic_root(p: Any, q: Any) -> np.ndarray:
    """The real root of t^3 + p t + q = 0 for p >= 0 (vectorised, numerically stable).

    Cardano's formula t = u + v, u = cbrt(-q/2 + sqrt(D)), v = cbrt(-q/2 - sqrt(D)),
    D = q^2/4 + p^3/27, loses every digit in ``v`` when |q| is small (``v`` ~ ``-u``).
    Since u v = -p/3 and u^3 + v^3 = -q, the same root is

        t = -q / (u^2 + p/3 + v^2),   v = -p / (3 u),

    a ratio of positive terms, accurate to a few ulp for all p >= 0 and q. The sign of q
    is handled by the odd symmetry t(p, -q) = -t(p, q).

    Args:
        p: coefficient of t, >= 0 (array-like).
        q: constant term (array-like, broadcast with p).

    Returns:
        the real root t (broadcast shape).
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    if np.any(p < 0):
        raise InputError("depressed_cubic_root: p must be >= 0 (one real root)")
    h = 0.5 * np.abs(q)  # -q/2 for q <= 0
    p3 = p / 3.0
    sqrt_d = np.hypot(h, p3 * np.sqrt(p3))  # sqrt(D) without under/overflow
    u = np.cbrt(h + sqrt_d)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = p3 / u  # |v|; the sign is absorbed in the identity below
        t = 2.0 * h / (u * u + p3 + v * v)
    t = np.where(h == 0.0, 0.0, t)  # q = 0: t = 0 (also p = q = 0)
    return np.copysign(t, -q)


def deflection_paper(tau_r: Any, f_r: Any) -> np.ndarray:
    """Normalised mid-point deflection delta_CR: the real root of Eq. 9 (Cardano, Eq. 10).

    delta_CR^3 + (tau_R / 2) delta_CR - f_CR / 8 = 0.

    Args:
        tau_r: normalised initial tension tau / ES [-], >= 0.
        f_r: normalised contact force f_c / ES [-], >= 0.

    Returns:
        delta_CR = delta_C / l [-].
    """
    tau_r = _as_float_array(tau_r, "tau_R")
    f_r = _as_float_array(f_r, "f_CR")
    _check_nonneg(tau_r, "tau_R")
    _check_nonneg(f_r, "f_CR")
    return depressed_cubic_root(0.5 * tau_r, -0.125 * f_r)


def elongation_at_deflection(d: Any, x: Any = 0.5) -> np.ndarray:
    """Relative elongation dl_R of Eq. 6 for a lateral deflection d at fraction x.

    dl_R = sqrt(d^2 + x^2) + sqrt(d^2 + (1 - x)^2) - 1, evaluated without cancellation as
    d^2 / (l_aR + x) + d^2 / (l_bR + 1 - x). At x = 1/2 this is Eq. 7.

    Args:
        d: normalised lateral deflection delta_C / l [-].
        x: contact fraction |AI| / l [-], in [0, 1].

    Returns:
        dl_R = dl / l [-].
    """
    d = np.asarray(d, dtype=float)
    x = np.asarray(x, dtype=float)
    d2 = d * d
    la = np.sqrt(x * x + d2)
    lb = np.sqrt((1.0 - x) ** 2 + d2)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = d2 / (la + x) + d2 / (lb + 1.0 - x)
    return np.where(d2 == 0.0, 0.0, e)


def delta_tau_paper(tau: Any, f_c: Any, es: Any) -> np.ndarray:
    """Tension increase for a mid-point contact, paper model (Eq. 4, 7, 10) [N].

    dtau = ES * (sqrt(1 + 4 delta_CR^2) - 1), with delta_CR the root of Eq. 9. This is the
    composition the printed Eq. 11 should state (see :func:`eq11_corrected` and
    docs/collision.md). Vectorised: tau, f_c and es broadcast.

    Args:
        tau: initial cable tension [N], >= 0.
        f_c: contact force [N], >= 0.
        es: stiffness product ES [N], > 0.

    Returns:
        dtau [N].
    """
    tau = _as_float_array(tau, "tau")
    f_c = _as_float_array(f_c, "f_c")
    es = _check_es(es)
    _check_nonneg(tau, "tau")
    _check_nonneg(f_c, "f_c")
    d = depressed_cubic_root(0.5 * tau / es, -0.125 * f_c / es)
    return es * elongation_at_deflection(d, 0.5)


def _eq11_cube_roots(tau: Any, f_c: Any, es: Any) -> tuple[np.ndarray, ...]:
    """The terms shared by both readings of Eq. 11: tau_R = tau / ES and the real cube
    roots u, v = cbrt(A +- sqrt D), A = f_R / 16, D = f_R^2 / 256 + tau_R^3 / 216 [-]."""
    tau_r = np.asarray(tau, dtype=float) / np.asarray(es, dtype=float)
    f_r = np.asarray(f_c, dtype=float) / np.asarray(es, dtype=float)
    a = f_r / 16.0
    sd = np.sqrt(f_r**2 / 256.0 + tau_r**3 / 216.0)
    return tau_r, np.cbrt(a + sd), np.cbrt(a - sd)


def eq11_corrected(tau: Any, f_c: Any, es: Any) -> np.ndarray:
    """The composition of Eq. 4, 7 and 10 written out as one formula (what Eq. 11 should be).

    With A = f_CR/16, D = f_CR^2/256 + tau_R^3/216 and real cube roots,

        dtau_R = -1 + 2 sqrt( cbrt(A + sqrt D)^2 + cbrt(A - sqrt D)^2 - tau_R/3 + 1/4 ).

    The ``- tau_R/3`` is the cross term 2 u v of (u + v)^2 (u v = cbrt(A^2 - D) =
    -tau_R/6); the printed Eq. 11 drops it and has ``- 1/4`` for ``+ 1/4``. This literal
    form loses digits for small f_c (cancellation in A - sqrt D and in the final
    ``-1 + 2 sqrt(...)``): use :func:`delta_tau_paper`; this exists to document and test
    the derivation.

    Returns:
        dtau [N].
    """
    tau_r, u, v = _eq11_cube_roots(tau, f_c, es)
    return np.asarray(es) * (-1.0 + 2.0 * np.sqrt(u * u + v * v - tau_r / 3.0 + 0.25))


def eq11_printed(tau: Any, f_c: Any, es: Any) -> np.ndarray:
    """Eq. 11 exactly as printed in our copy of the paper, evaluated with real cube roots.

    dtau_R = -1 + 2 ( cbrt(A + sqrt D)^2 + cbrt(A - sqrt D)^2 - 1/4 )^(1/2). The square-root
    argument is negative for every physical input with ES >> tau, f_c (it is about
    delta_CR^2 + tau_R/3 - 1/4), so the result is complex; returned as complex [N].
    Kept only to document the discrepancy (docs/collision.md).
    """
    _, u, v = _eq11_cube_roots(tau, f_c, es)
    inner = (u * u + v * v - 0.25).astype(complex)
    return np.asarray(es) * (-1.0 + 2.0 * np.sqrt(inner))


# ----------------------------------------------------------------- the exact model
def _exact_terms(d: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elongation e = l_aR + l_bR - 1 and S = |u_a + u_b| at deflection d, fraction x.

    Both written without cancellation for small d; analytic in d (complex-step safe):
        l_a l_b - x(1-x) = d^2 (x^2 + (1-x)^2 + d^2) / (l_a l_b + x(1-x)),
        S^2 = 2 (1 + u_a . u_b) = 2 d^2 (1 + (x^2 + (1-x)^2 + d^2)/(l_a l_b + x(1-x))) / (l_a l_b).
    """
    d2 = d * d
    xb = 1.0 - x
    la = np.sqrt(x * x + d2)
    lb = np.sqrt(xb * xb + d2)
    e = d2 / (la + x) + d2 / (lb + xb)
    prod = la * lb
    q = x * xb
    s = d * np.sqrt(2.0 * (1.0 + (x * x + xb * xb + d2) / (prod + q)) / prod)
    return e, s


def deflection_exact(
    tau_r: Any, f_r: Any, x: Any = 0.5, *, max_iter: int = 100, rtol: float = 1e-15
) -> np.ndarray:
    """Normalised deflection d = delta_C / l of the exact model (vectorised Newton).

    Solves G(d) = (tau_R + e(d)) S(d) - f_CR = 0 for d >= 0, where e is the relative
    elongation (Eq. 6) and S = |u_a + u_b| the magnitude of the sum of the two unit
    vectors from I towards A and B. G is strictly increasing in d (the angle A-I-B closes
    as d grows), so the root is unique. Start: the small-deflection cubic
    (tau_R + k d^2 / 2) k d = f_CR with k = 1/(x (1 - x)) (exact at d -> 0); then Newton
    steps with a complex-step derivative, kept inside a bracket [lo, hi] (bisection when
    a step leaves it).

    Args:
        tau_r: tau / ES [-], >= 0.
        f_r: f_c / ES [-], >= 0.
        x: contact fraction from the exit point A, in (0, 1).
        max_iter: iteration cap.
        rtol: relative step tolerance.

    Returns:
        d [-] (broadcast shape). NaN where an input is NaN.
    """
    tau_r = _as_float_array(tau_r, "tau_R")
    f_r = _as_float_array(f_r, "f_CR")
    x = _check_fraction(x)
    _check_nonneg(tau_r, "tau_R")
    _check_nonneg(f_r, "f_CR")
    tau_r, f_r, x = np.broadcast_arrays(tau_r, f_r, x)
    shape = tau_r.shape
    tau_r = tau_r.ravel().copy()
    f_r = f_r.ravel().copy()
    x = x.ravel().copy()
    out = np.zeros(tau_r.shape)
    nan = np.isnan(tau_r) | np.isnan(f_r) | np.isnan(x)
    out[nan] = np.nan
    act = np.nonzero(~nan & (f_r > 0))[0]
    if act.size == 0:
        return out.reshape(shape)
    tr, fr, xx = tau_r[act], f_r[act], x[act]
    k = 1.0 / (xx * (1.0 - xx))
    s0 = depressed_cubic_root(2.0 * k * tr, -2.0 * k * fr)
    d = s0 / k
    lo = np.zeros_like(d)
    hi = np.full_like(d, np.inf)
    todo = np.ones(d.shape, dtype=bool)
    for _ in range(max_iter):
        idx = np.nonzero(todo)[0]
        if idx.size == 0:
            break
        dd = d[idx]
        h = np.maximum(dd * 1e-30, 1e-300)
        e, s = _exact_terms(dd + 1j * h, xx[idx])
        g_c = (tr[idx] + e) * s - fr[idx]
        g = g_c.real
        dg = g_c.imag / h
        neg = g < 0
        lo[idx] = np.where(neg, dd, lo[idx])
        hi[idx] = np.where(neg, hi[idx], dd)
        with np.errstate(divide="ignore", invalid="ignore"):
            new = dd - g / dg
        lo_i, hi_i = lo[idx], hi[idx]
        bad = ~((new >= lo_i) & (new <= hi_i)) | ~np.isfinite(new)
        fallback = np.where(np.isfinite(hi_i), 0.5 * (lo_i + hi_i), 2.0 * dd)
        new = np.where(g == 0, dd, np.where(bad, fallback, new))
        # g is a difference of O(f_CR) terms: below a few ulps of them it is rounding
        # noise, and Newton can then oscillate by several ulps of d forever
        noise = 8.0 * np.finfo(float).eps * (fr[idx] + np.abs((tr[idx] + e.real) * s.real))
        conv = (
            (np.abs(new - dd) <= rtol * np.abs(new))
            | (np.abs(g) <= noise)
            | (g == 0)
            | (np.isfinite(hi[idx]) & (hi[idx] - lo[idx] <= 4.0 * np.finfo(float).eps * hi[idx]))
        )
        d[idx] = new
        todo[idx[conv]] = False
    else:  # pragma: no cover - a guard; the noise-floor test above ends every case seen
        raise InputError(f"deflection_exact: Newton did not converge in {max_iter} iterations")
    out[act] = d
    return out.reshape(shape)


def _contact_inputs(
    tau: Any, value: Any, name: str, es: Any, x: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validated (tau, value, ES, x) of the exact contact model: tau, value >= 0 [N]."""
    tau = _as_float_array(tau, "tau")
    value = _as_float_array(value, name)
    es = _check_es(es)
    _check_nonneg(tau, "tau")
    _check_nonneg(value, name)
    return tau, value, es, _check_fraction(x)


def delta_tau_exact(tau: Any, f_c: Any, es: Any, x: Any = 0.5) -> np.ndarray:
    """Tension increase for a contact at fraction x, exact geometric model [N].

    See :func:`deflection_exact`; dtau = ES * e(d), e the relative elongation of Eq. 6.
    Vectorised: tau, f_c, es and x broadcast.

    Args:
        tau: initial cable tension [N], >= 0.
        f_c: contact force magnitude [N], >= 0.
        es: stiffness product ES [N], > 0.
        x: contact fraction from the exit point A (x = 0) to the anchor B (x = 1), in (0, 1).

    Returns:
        dtau [N].
    """
    tau, f_c, es, x = _contact_inputs(tau, f_c, "f_c", es, x)
    d = deflection_exact(tau / es, f_c / es, x)
    return es * elongation_at_deflection(d, x)


def contact_force_exact(tau: Any, delta_tau: Any, es: Any, x: Any = 0.5) -> np.ndarray:
    """Contact force that produces the tension increase delta_tau at fraction x (exact) [N].

    Closed form (inverse of :func:`delta_tau_exact`): the contact point I with
    |AI| + |IB| = l (1 + e), e = delta_tau / ES, lies on the ellipse with foci A and B and
    semi-axes a = (1 + e)/2, b = sqrt(e (2 + e))/2 (normalised), so at the axial position
    x its deflection is d = b sqrt(1 - (x - 1/2)^2 / a^2), and f_c = (tau + delta_tau) S(d).

    Args:
        tau: initial cable tension [N], >= 0.
        delta_tau: tension increase [N], >= 0.
        es: stiffness product ES [N], > 0.
        x: contact fraction in (0, 1).

    Returns:
        f_c [N].
    """
    tau, dt, es, x = _contact_inputs(tau, delta_tau, "delta_tau", es, x)
    e = dt / es
    a = 0.5 * (1.0 + e)
    b = 0.5 * np.sqrt(e * (2.0 + e))
    d = b * np.sqrt(1.0 - ((x - 0.5) / a) ** 2)
    _, s = _exact_terms(d, x)
    s = np.where(d == 0.0, 0.0, s)
    return es * (tau / es + e) * s


# ------------------------------------------------------------------ contact ranges
def worst_contact_fraction(x_min: Any, x_max: Any) -> np.ndarray:
    """The fraction in [x_min, x_max] with the smallest tension increase for a given force.

    The exact model's dtau(x) is symmetric about x = 1/2 and increases with x (1 - x)
    (docs/collision.md, tested in tests/test_collision.py), so the minimum over an
    interval is at the end farther from 1/2. NaN ranges stay NaN.
    """
    x0 = _check_fraction(x_min, "x_min")
    x1 = _check_fraction(x_max, "x_max")
    if np.any(x0 > x1):
        raise InputError("contact range: x_min must be <= x_max")
    return np.where(x0 * (1.0 - x0) <= x1 * (1.0 - x1), x0, x1)


@dataclass(frozen=True)
class ContactRanges:
    """Per-cable ranges of contact fractions a human can reach, at one or N poses.

    Fractions run from the exit point A_i (x = 0) to the platform anchor B_i (x = 1).

    Attributes:
        x_min: lowest reachable fraction, (m,) or (N, m) [-]; NaN if unreachable.
        x_max: highest reachable fraction, same shape [-]; NaN if unreachable.
        reachable: whether any part of the cable is in the band, same shape.
        length: cable length |A_i B_i| [m], same shape.
        z_band: the human-reachable height band (z_lo, z_hi) [m].
        end_margin: distance kept from each cable end [m].
    """

    x_min: np.ndarray
    x_max: np.ndarray
    reachable: np.ndarray
    length: np.ndarray
    z_band: tuple[float, float]
    end_margin: float

    @property
    def x_worst(self) -> np.ndarray:
        """The fraction of each range with the smallest tension increase [-] (NaN: none)."""
        return worst_contact_fraction(self.x_min, self.x_max)

    def union(self) -> ContactRanges:
        """The per-cable union over the poses of (N, m) ranges -> (m,) ranges.

        A threshold built on the union is safe at every one of the poses (it is the
        smallest tension increase over all of them).
        """
        if self.x_min.ndim == 1:
            return self
        reach = np.any(self.reachable, axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
            x0 = np.nanmin(self.x_min, axis=0)
            x1 = np.nanmax(self.x_max, axis=0)
        x0 = np.where(reach, x0, np.nan)
        x1 = np.where(reach, x1, np.nan)
        return ContactRanges(
            x_min=x0,
            x_max=x1,
            reachable=reach,
            length=np.nanmax(self.length, axis=0),
            z_band=self.z_band,
            end_margin=self.end_margin,
        )


def contact_ranges(
    robot: Robot,
    poses: Any,
    z_band: Sequence[float] = (0.5, 2.0),
    end_margin: float = 0.1,
) -> ContactRanges:
    """Fractions of each cable that lie in a human-reachable height band, at poses.

    The cable i runs straight from A_i = robot.a[i] (with a pulley: from the point C_i
    where it leaves the pulley, :meth:`cdpr_ws.model.Model.exit_points`) to B_i = p + R
    b_i (B_i = A_i - l_i u_i, l_i the free length), so the height at fraction x is
    z(x) = z_A + x (z_B - z_A); the reachable set is {x in [0, 1] : z_lo <= z(x) <= z_hi},
    shrunk by ``end_margin`` metres at each end (a hand cannot press the free cable at its
    pulley or at the platform; ASSUMPTION, default 0.1 m, about one hand breadth).

    Args:
        robot: the robot.
        poses: (6,) or (N, 6) poses [m, rad].
        z_band: (z_lo, z_hi) reachable heights in the base frame [m].
        end_margin: distance kept from each cable end [m], >= 0.

    Returns:
        :class:`ContactRanges` with (m,) arrays for one pose, (N, m) for N poses.
    """
    if len(z_band) != 2:
        raise InputError(f"z_band: expected (z_lo, z_hi), got {z_band!r}")
    z_lo, z_hi = float(z_band[0]), float(z_band[1])
    if not (math.isfinite(z_lo) and math.isfinite(z_hi)) or z_lo > z_hi:
        raise InputError(f"z_band: expected finite z_lo <= z_hi [m], got {z_band!r}")
    if not math.isfinite(end_margin) or end_margin < 0:
        raise InputError(f"end_margin must be a finite distance >= 0 [m], got {end_margin!r}")
    single = np.ndim(poses) == 1
    model = get_model(robot)
    st = model.statics(poses)
    if robot.pulleys is None:
        exits, length = np.broadcast_to(robot.a, st.u.shape), st.lengths
    else:  # the free segments start at C_i, where the cables leave their pulleys
        exits, length = model.exit_points(poses)
    b_pts = exits - length[..., None] * st.u  # (N, m, 3)
    za = exits[..., 2]
    zb = b_pts[..., 2]
    dz = zb - za
    with np.errstate(divide="ignore", invalid="ignore"):
        x_lo_z = (z_lo - za) / dz
        x_hi_z = (z_hi - za) / dz
    flat = np.abs(dz) < 1e-12
    inside_flat = (za >= z_lo) & (za <= z_hi)
    x0 = np.where(flat, np.where(inside_flat, 0.0, np.nan), np.minimum(x_lo_z, x_hi_z))
    x1 = np.where(flat, np.where(inside_flat, 1.0, np.nan), np.maximum(x_lo_z, x_hi_z))
    margin = end_margin / length
    x0 = np.maximum(x0, margin)
    x1 = np.minimum(x1, 1.0 - margin)
    x0 = np.maximum(x0, np.nextafter(0.0, 1.0))
    x1 = np.minimum(x1, np.nextafter(1.0, 0.0))
    reach = np.isfinite(x0) & np.isfinite(x1) & (x0 <= x1)
    x0 = np.where(reach, x0, np.nan)
    x1 = np.where(reach, x1, np.nan)
    if single:
        x0, x1, reach, length = x0[0], x1[0], reach[0], length[0]
    return ContactRanges(
        x_min=x0,
        x_max=x1,
        reachable=reach,
        length=np.array(length),
        z_band=(z_lo, z_hi),
        end_margin=float(end_margin),
    )


# ----------------------------------------------------------------------- thresholds
def _contact_fraction(contact: Any) -> np.ndarray | None:
    """None for the paper's mid-point model, else the worst fraction(s) to evaluate."""
    if isinstance(contact, str):
        if contact == "mid":
            return None
        raise InputError(f"contact: expected 'mid', a fraction or (x_min, x_max), got {contact!r}")
    if isinstance(contact, ContactRanges):
        return contact.x_worst
    if isinstance(contact, tuple) or (isinstance(contact, list) and len(contact) == 2):
        if len(contact) != 2:
            raise InputError(f"contact: expected (x_min, x_max), got {contact!r}")
        return worst_contact_fraction(contact[0], contact[1])
    return _check_fraction(contact, "contact")


def admissible_tension_increase(
    tau: Any, f_adm: float, es: Any, contact: Any = "mid"
) -> np.ndarray:
    """The tension increase dtau_adm that the admissible force f_adm produces [N].

    Args:
        tau: initial (feed-forward) tensions [N], any shape; >= 0.
        f_adm: admissible contact force [N], >= 0.
        es: stiffness product ES [N].
        contact: ``"mid"``: the paper's mid-point model (:func:`delta_tau_paper`);
            a fraction x: the exact model at x; ``(x_min, x_max)`` (scalars or arrays that
            broadcast with ``tau``, e.g. (m,) per-cable ranges) or a
            :class:`ContactRanges`: the smallest dtau over the range (exact model at the
            end farther from 1/2), i.e. the value a threshold that must stay safe over the
            whole range has to use. A NaN range (cable out of reach) gives +inf.

    Returns:
        dtau_adm [N], broadcast shape.
    """
    if not isinstance(f_adm, (int, float, np.floating, np.integer)) or not math.isfinite(f_adm):
        raise InputError(f"f_adm must be a finite force [N], got {f_adm!r}")
    if f_adm < 0:
        raise InputError(f"f_adm must be >= 0 [N], got {f_adm!r}")
    x = _contact_fraction(contact)
    if x is None:
        return delta_tau_paper(tau, f_adm, es)
    tau = _as_float_array(tau, "tau")
    unreachable = np.isnan(x)
    x_eval = np.where(unreachable, 0.5, x)
    dt = delta_tau_exact(tau, f_adm, es, x_eval)
    return np.where(np.broadcast_to(unreachable, dt.shape), np.inf, dt)


def tension_threshold(tau_ff: Any, f_adm: float, es: Any, contact: Any = "mid") -> np.ndarray:
    """Admissible tension tau_adm = tau_ff + dtau_adm(tau_ff, f_adm) (paper Algorithm 1) [N].

    See :func:`admissible_tension_increase` for ``contact``.
    """
    tau_ff = _as_float_array(tau_ff, "tau_ff")
    return tau_ff + admissible_tension_increase(tau_ff, f_adm, es, contact)


# ---------------------------------------------------------------------- calibration
CALIBRATION_COLUMNS = ("tau", "f_c", "tau_total")
X_MIN = 1e-5
"""Smallest contact fraction (and 1 - largest) accepted in a calibration file and by the
CLI's ``--contact`` [-]."""
ES_MIN, ES_MAX = 1.0, 1.0e9
"""Accepted range of a stiffness product ES given by the user (CLI ``--es``) [N]: a
softer cable than 1 N is not a cable."""
CONFIDENCE_RANGE = (0.5, 1.0 - 1e-6)
"""Accepted confidence levels of :func:`calibrate_es` [-]."""


@dataclass(frozen=True)
class CalibrationData:
    """Calibration samples (paper section 2.3 / 4.4).

    Attributes:
        tau: initial tension before the contact [N], (n,).
        f_c: applied lateral force [N], (n,).
        tau_total: measured tension with the force applied, tau + dtau [N], (n,).
        x: contact fraction per sample, (n,), or None for the mid-point.
        rows: the file line number of each sample (1-based), (n,).
        source: file name or description.
    """

    tau: np.ndarray
    f_c: np.ndarray
    tau_total: np.ndarray
    x: np.ndarray | None = None
    rows: np.ndarray | None = None
    source: str = "<array>"

    def __post_init__(self) -> None:
        n = None
        for name in ("tau", "f_c", "tau_total", "x"):
            v = getattr(self, name)
            if v is None:
                continue
            arr = np.asarray(v, dtype=float)
            if arr.ndim != 1:
                raise InputError(f"{self.source}: {name} must be 1-D, got shape {arr.shape}")
            if n is not None and arr.shape[0] != n:
                raise InputError(f"{self.source}: {name} has {arr.shape[0]} values, expected {n}")
            n = arr.shape[0]
            if not np.all(np.isfinite(arr)):
                raise InputError(f"{self.source}: {name} has non-finite values")
            object.__setattr__(self, name, arr)
        rows = np.arange(1, n + 1) if self.rows is None else np.asarray(self.rows, dtype=int)
        object.__setattr__(self, "rows", rows)
        if np.any(self.tau < 0) or np.any(self.f_c < 0):
            raise InputError(f"{self.source}: tau and f_c must be >= 0 [N]")
        if self.x is not None:
            _check_fraction(self.x, f"{self.source}: x")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.tau.shape[0])

    @property
    def delta_tau(self) -> np.ndarray:
        """Measured tension increase tau_total - tau [N]."""
        return self.tau_total - self.tau


def read_calibration_csv(path: str | Path) -> CalibrationData:
    """Read calibration samples from CSV (format: docs/collision.md#calibration-csv).

    A header row names the columns ``tau``, ``f_c``, ``tau_total`` (all [N]) and optionally
    ``x`` (contact fraction, default the mid-point); other columns are ignored. Lines
    starting with ``#`` and blank lines are skipped.

    Raises:
        DataFileError: naming the file, and the line, column and value where relevant.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise DataFileError(f"{path}: cannot read calibration file: {err}") from err
    lines = [
        (i + 1, line)
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise DataFileError(f"{path}: empty calibration file (no header row)")
    reader = csv.reader([line for _, line in lines])
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CALIBRATION_COLUMNS if c not in header]
    if missing:
        raise DataFileError(
            f"{path}: line {lines[0][0]}: missing column(s) {', '.join(map(repr, missing))} "
            f"(found {', '.join(map(repr, header))}; required: {', '.join(CALIBRATION_COLUMNS)})"
        )
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise DataFileError(f"{path}: line {lines[0][0]}: duplicate column(s) {dup}")
    wanted = [*CALIBRATION_COLUMNS, *(["x"] if "x" in header else [])]
    col = {c: header.index(c) for c in wanted}
    values: dict[str, list[float]] = {c: [] for c in wanted}
    line_numbers: list[int] = []
    for (lineno, _), row in zip(lines[1:], rows[1:], strict=True):
        if len(row) < len(header):
            raise DataFileError(
                f"{path}: line {lineno}: {len(row)} fields, expected {len(header)} "
                f"({', '.join(header)})"
            )
        for c in wanted:
            raw = row[col[c]].strip()
            try:
                v = float(raw)
            except ValueError as err:
                raise DataFileError(
                    f"{path}: line {lineno}, column {c!r}: not a number: {raw!r}"
                ) from err
            if not math.isfinite(v):
                raise DataFileError(f"{path}: line {lineno}, column {c!r}: not finite: {raw!r}")
            if c in ("tau", "f_c") and v < 0:
                raise DataFileError(f"{path}: line {lineno}, column {c!r}: must be >= 0: {raw!r}")
            if c == "x" and not X_MIN <= v <= 1.0 - X_MIN:
                raise DataFileError(
                    f"{path}: line {lineno}, column 'x': contact fraction must be in "
                    f"[{X_MIN:g}, 1 - {X_MIN:g}]: {raw!r}"
                )
            values[c].append(v)
        line_numbers.append(lineno)
    if not line_numbers:
        raise DataFileError(f"{path}: no data rows after the header")
    return CalibrationData(
        tau=np.array(values["tau"]),
        f_c=np.array(values["f_c"]),
        tau_total=np.array(values["tau_total"]),
        x=np.array(values["x"]) if "x" in values else None,
        rows=np.array(line_numbers),
        source=str(path),
    )


@dataclass(frozen=True)
class CalibrationResult:
    """Result of :func:`calibrate_es`.

    Attributes:
        es: fitted stiffness product ES [N].
        es_ci: (low, high) confidence interval of ES [N] (from the interval of log ES).
        offset: fitted tension offset [N] (0 when not fitted).
        offset_ci: (low, high) interval of the offset [N] ((0, 0) when not fitted).
        confidence: confidence level of the intervals [-].
        fit_offset: whether the offset was fitted.
        n_points: number of samples in the file.
        inliers: (n,) bool, samples used in the final fit.
        outlier_rows: file line numbers of the rejected samples.
        residuals: (n,) measured dtau - model dtau [N], at the final parameters.
        delta_tau_model: (n,) model dtau (including the offset) [N].
        rel_error: (n,) |dtau_th - dtau_m| / dtau_th (paper section 2.3) [-]; NaN where
            dtau_th <= 0.
        mean_rel_error: mean of rel_error over the inliers [-].
        max_rel_error: max of rel_error over the inliers [-].
        rmse: root mean square of the inlier residuals [N].
        dof: degrees of freedom of the final fit (inliers - parameters).
        z_max: the outlier rule's modified z-score limit.
        source: where the data came from.
        exact_fit: the inliers fit the model exactly (residual standard deviation below
            1e-9 of the largest dtau, e.g. repeated rows): the residuals estimate no noise,
            so the intervals have zero width and mean nothing (a
            :class:`~cdpr_ws.errors.CdprWarning` is emitted too).
    """

    es: float
    es_ci: tuple[float, float]
    offset: float
    offset_ci: tuple[float, float]
    confidence: float
    fit_offset: bool
    n_points: int
    inliers: np.ndarray
    outlier_rows: np.ndarray
    residuals: np.ndarray
    delta_tau_model: np.ndarray
    rel_error: np.ndarray
    mean_rel_error: float
    max_rel_error: float
    rmse: float
    dof: int
    z_max: float
    source: str = "<array>"
    exact_fit: bool = False
    data: CalibrationData | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (cables/rows 1-based as in the file)."""
        return {
            "source": self.source,
            "es": self.es,
            "es_ci": list(self.es_ci),
            "offset": self.offset,
            "offset_ci": list(self.offset_ci),
            "fit_offset": self.fit_offset,
            "confidence": self.confidence,
            "n_points": self.n_points,
            "n_used": int(np.count_nonzero(self.inliers)),
            "outlier_rows": [int(r) for r in self.outlier_rows],
            "residuals": self.residuals.tolist(),
            "rel_error": self.rel_error.tolist(),
            "mean_rel_error": self.mean_rel_error,
            "max_rel_error": self.max_rel_error,
            "rmse": self.rmse,
            "dof": self.dof,
            "exact_fit": self.exact_fit,
            "outlier_rule": f"modified z-score |0.6745 (r - median r) / MAD| > {self.z_max}",
        }


def _model_delta_tau(data: CalibrationData, es: float) -> np.ndarray:
    if data.x is None:
        return delta_tau_paper(data.tau, data.f_c, es)
    return delta_tau_exact(data.tau, data.f_c, es, data.x)


def calibrate_es(
    data: CalibrationData,
    *,
    fit_offset: bool = False,
    confidence: float = 0.95,
    z_max: float = 3.5,
    es_bounds: tuple[float, float] = (1.0, 1.0e8),
) -> CalibrationResult:
    """Fit ES (and optionally a tension offset) to calibration samples.

    Model: measured dtau_i = tau_total_i - tau_i = dtau(tau_i, f_c,i; ES) + offset, with
    dtau the paper's mid-point model (or the exact model at the samples' ``x``).
    Procedure (docs/collision.md#calibration):

    1. start: the best of 61 log-spaced ES values in ``es_bounds`` (no starting guess);
    2. robust fit: non-linear least squares on log ES (and the offset) with the soft-L1
       loss (scipy.optimize.least_squares), scale = 1.4826 MAD of the start residuals;
    3. outliers: residuals r of the robust fit with a modified z-score
       |0.6745 (r - median r) / MAD| > ``z_max`` (Iglewicz and Hoaglin; 3.5 by default);
       none are rejected when MAD = 0 or when rejecting would leave too few points;
    4. final fit: ordinary least squares on the inliers; covariance s^2 (J^T J)^-1 with
       s^2 = RSS / (n - p); the interval is Student-t on log ES (so it stays positive)
       and on the offset.

    Args:
        data: the samples (:func:`read_calibration_csv`).
        fit_offset: also fit a constant tension offset [N].
        confidence: confidence level of the intervals, in (0, 1).
        z_max: outlier limit on the modified z-score.
        es_bounds: (low, high) search range of ES [N].

    Returns:
        :class:`CalibrationResult`.

    Raises:
        DataFileError: fewer samples than parameters + 1, no informative sample, a
            numeric overflow (absurd tensions), or a fit that runs to a bound of
            ``es_bounds`` (the data do not determine ES, e.g. tau_total < tau).
        InputError: ``confidence`` outside [0.5, 1 - 1e-6] or ``z_max`` not finite > 0.
    """

    if not CONFIDENCE_RANGE[0] <= confidence <= CONFIDENCE_RANGE[1]:
        raise InputError(
            f"confidence must be in [{CONFIDENCE_RANGE[0]:g}, {CONFIDENCE_RANGE[1]:g}], "
            f"got {confidence!r}"
        )
    if not (math.isfinite(z_max) and z_max > 0):
        raise InputError(f"z_max must be a finite number > 0, got {z_max!r}")
    try:
        with np.errstate(over="raise", invalid="ignore", divide="ignore"):
            return _calibrate_es(data, fit_offset, confidence, z_max, es_bounds)
    except (OverflowError, FloatingPointError) as err:
        raise DataFileError(
            f"{data.source}: numeric overflow while fitting ES ({err}); the tensions or "
            f"forces are out of any physical range"
        ) from err


def _calibrate_es(
    data: CalibrationData,
    fit_offset: bool,
    confidence: float,
    z_max: float,
    es_bounds: tuple[float, float],
) -> CalibrationResult:
    from scipy import optimize, stats

    n_par = 2 if fit_offset else 1
    if data.n <= n_par:
        raise DataFileError(
            f"{data.source}: {data.n} sample(s), but fitting {n_par} parameter(s) "
            f"({'ES and offset' if fit_offset else 'ES'}) needs at least {n_par + 1}"
        )
    if not np.any(data.f_c > 0):
        raise DataFileError(f"{data.source}: column 'f_c': every force is 0, ES is not observable")
    meas = data.delta_tau

    def resid(theta: np.ndarray, sub: CalibrationData) -> np.ndarray:
        es = math.exp(theta[0])
        off = theta[1] if fit_offset else 0.0
        return sub.delta_tau - _model_delta_tau(sub, es) - off

    # 1. start from a log-spaced scan
    lo_b, hi_b = math.log(es_bounds[0]), math.log(es_bounds[1])
    grid = np.linspace(lo_b, hi_b, 61)
    costs = []
    for g in grid:
        r = meas - _model_delta_tau(data, math.exp(g))
        if fit_offset:
            r = r - np.median(r)
        costs.append(np.sum(np.abs(r)))
    g0 = grid[int(np.argmin(costs))]
    r0 = meas - _model_delta_tau(data, math.exp(g0))
    theta0 = np.array([g0, float(np.median(r0))] if fit_offset else [g0])
    bounds = ([lo_b, -np.inf], [hi_b, np.inf]) if fit_offset else ([lo_b], [hi_b])

    # 2. robust fit
    r_start = resid(theta0, data)
    mad0 = float(np.median(np.abs(r_start - np.median(r_start))))
    scale = max(1.4826 * mad0, 1e-6 * max(1.0, float(np.max(np.abs(meas)))))
    rob = optimize.least_squares(
        resid, theta0, args=(data,), loss="soft_l1", f_scale=scale, bounds=bounds
    )
    # 3. outliers (modified z-score of the robust residuals)
    r_rob = resid(rob.x, data)
    med = float(np.median(r_rob))
    mad = float(np.median(np.abs(r_rob - med)))
    if mad > 0:
        z = 0.6745 * (r_rob - med) / mad
        inl = np.abs(z) <= z_max
    else:
        inl = np.ones(data.n, dtype=bool)
    if np.count_nonzero(inl) <= n_par or not np.any(data.f_c[inl] > 0):
        inl = np.ones(data.n, dtype=bool)
    sub = CalibrationData(
        tau=data.tau[inl],
        f_c=data.f_c[inl],
        tau_total=data.tau_total[inl],
        x=None if data.x is None else data.x[inl],
        rows=data.rows[inl],
        source=data.source,
    )
    # 4. final ordinary least squares on the inliers
    fin = optimize.least_squares(resid, rob.x, args=(sub,), bounds=bounds, x_scale="jac")
    theta = fin.x
    es = math.exp(theta[0])
    off = float(theta[1]) if fit_offset else 0.0
    n_used = sub.n
    dof = n_used - n_par
    rss = float(np.sum(fin.fun**2))
    jac = fin.jac
    s2 = rss / dof
    exact = math.sqrt(s2) <= 1e-9 * max(1.0, float(np.max(np.abs(meas))))
    if exact:
        warnings.warn(
            f"{data.source}: the {n_used} samples used fit the model exactly (residual "
            f"standard deviation {math.sqrt(s2):.3g} N): they estimate no noise, so the "
            f"{100 * confidence:g} % interval of ES has zero width and means nothing "
            "(repeated rows? measure each sample independently)",
            CdprWarning,
            stacklevel=3,  # the caller of calibrate_es
        )
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(n_par, np.inf)
    if min(theta[0] - lo_b, hi_b - theta[0]) <= 1e-6 * (hi_b - lo_b):
        bound = es_bounds[0] if theta[0] - lo_b < hi_b - theta[0] else es_bounds[1]
        raise DataFileError(
            f"{data.source}: the data do not determine ES: the fit ran to the bound "
            f"ES = {bound:g} N of the search range [{es_bounds[0]:g}, {es_bounds[1]:g}] N "
            f"(check that tau_total - tau grows with f_c and is > 0)"
        )
    tq = float(stats.t.ppf(0.5 + confidence / 2.0, dof))
    with np.errstate(over="ignore"):  # an unbounded interval is inf, not an error
        es_ci = (
            float(np.exp(theta[0] - tq * se[0])),
            float(np.exp(theta[0] + tq * se[0])),
        )
    off_ci = (off - tq * se[1], off + tq * se[1]) if fit_offset else (0.0, 0.0)

    model = _model_delta_tau(data, es) + off
    residuals = meas - model
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(model > 0, np.abs(model - meas) / model, np.nan)
    rel_in = rel[inl & np.isfinite(rel)]
    mean_rel = float(np.mean(rel_in)) if rel_in.size else float("nan")
    max_rel = float(np.max(rel_in)) if rel_in.size else float("nan")
    return CalibrationResult(
        es=es,
        es_ci=es_ci,
        offset=off,
        offset_ci=off_ci,
        confidence=float(confidence),
        fit_offset=fit_offset,
        n_points=data.n,
        inliers=inl,
        outlier_rows=data.rows[~inl],
        residuals=residuals,
        delta_tau_model=model,
        rel_error=rel,
        mean_rel_error=mean_rel,
        max_rel_error=max_rel,
        rmse=float(np.sqrt(np.mean(residuals[inl] ** 2))),
        dof=dof,
        z_max=float(z_max),
        source=data.source,
        exact_fit=bool(exact),
        data=data,
    )
