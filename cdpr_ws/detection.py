"""Streaming cable–human collision detection for a 1 kHz loop (paper section 4.3, Algorithm 1).

Every control period the detector receives the measured cable tensions ``tau_measured``
(m,) [N] and the feed-forward tensions ``tau_ff`` (m,) [N] and flags cable i when its
(filtered) tension exceeds the admissible tension

    tau_adm,i = tau_ff,i + dtau_adm(tau_ff,i, f_adm, ES, contact)       (Algorithm 1)

with ``dtau_adm`` from :mod:`cdpr_ws.collision`. All m cables are checked (the paper's
pseudocode loop ``i <- 1; while i < m`` skips cable m); flags latch until :meth:`reset`,
and the first detection time is kept.

Filters (:data:`FILTERS`, docs/detection-evidence.md has delays and noise figures):

* ``"paper"``: 5th-order Butterworth low-pass, 10 Hz at fs = 1 kHz (paper section 4.1), on
  the raw measured tension; the filtered tension is compared with tau_adm. DC group delay
  51.5 ms, white-noise gain 0.143.
* ``"residual"``: the same filter on the residual tau_measured - tau_ff, compared with
  dtau_adm (no lag between the filtered measurement and tau_ff during motion).
* ``"matched"``: 2nd-order Butterworth 9 Hz on the residual: the same white-noise gain as
  ``"paper"`` (so the same false-alarm rate for white noise) at half the delay (25 ms).
* ``"fast"``: 2nd-order Butterworth 30 Hz on the residual with a 3-sample persistence
  rule: ~9 ms reaction, no false alarms in an hour at the paper's noise level.
* ``"none"``: the raw residual.

Implementation: the filter's second-order sections (designed by scipy.signal) are run
in transposed direct form II, assembled into one block state-space so that one matrix
product per period advances the state of all m cables (state array (m, 2 n_sections)).
No Python loop over cables; no allocation beyond the returned flags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .collision import admissible_force, admissible_tension_increase
from .errors import InputError, UnknownNameError

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "FILTERS",
    "CollisionDetector",
    "DetectionEvaluation",
    "DetectionStep",
    "DetectionTrace",
    "EstimatorSpec",
    "FilterSpec",
    "ModelErrorEstimator",
    "SosBank",
    "ThresholdTable",
    "evaluate_detection",
    "filter_spec",
]


# ------------------------------------------------------------- model-error estimate
@dataclass(frozen=True)
class EstimatorSpec:
    """Settings of the online model-error estimate (:class:`ModelErrorEstimator`,
    docs/detection.md#model-error).

    Attributes:
        window: time constant of the exponential forgetting [s]: the estimate is a
            least-squares fit over roughly the last ``window`` seconds in which it was
            not frozen (bandwidth 1 / (2 pi window)).
        update_every: the fit is updated every this many samples (>= 1).
        freeze_fraction: the fit is frozen while the innovation of any cable exceeds
            this fraction of its dtau_adm (a candidate detection is pending), in (0, 1).
        max_error: bound on the estimated model error of every cable [N].
        tare_weight: weight of the start-up tare in the fit, as seconds of data [s].
        tare_time: the tare is the median of the raw residuals over this long from the
            start [s] (the running median until then, and no fit update): one odd first
            sample (a spike, a reading 3 N off) cannot set the offsets, nor freeze the fit
            from its first update (docs/detection.md#model-error).
        gain_prior: weight of the prior "no gain error" as seconds of data at a 10 N
            tension change [s] (keeps the fit defined while tau_ff does not move).
        threshold_at_estimate: look dtau_adm up at tau_ff + max(e, 0), the estimated true
            tension, instead of tau_ff: a contact on a cable whose true tension is above
            the model's is then flagged at f_adm, not later, at the cost of a smaller
            margin against noise (docs/detection.md#model-error). Off by default.
    """

    window: float = 60.0
    update_every: int = 10
    freeze_fraction: float = 0.5
    max_error: float = 15.0
    tare_weight: float = 0.1
    gain_prior: float = 1.0
    threshold_at_estimate: bool = False
    tare_time: float = 0.02

    def __post_init__(self) -> None:
        for name in ("window", "max_error", "tare_weight", "gain_prior", "tare_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"estimator: {name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.update_every, (int, np.integer)) and self.update_every >= 1):
            raise InputError(
                f"estimator: update_every must be an integer >= 1, got {self.update_every!r}"
            )
        if not (0.0 < self.freeze_fraction < 1.0):
            raise InputError(
                f"estimator: freeze_fraction must be in (0, 1), got {self.freeze_fraction!r}"
            )


class ModelErrorEstimator:
    """Online estimate of the slow model error of every cable's tension residual.

    Per cable i, the filtered residual y_i = filt(tau_m,i - tau_ff,i) is fitted by

        e_i = b_i + g_i (tau_ff,i - c_i) / s,      s = 10 N, c_i = tau_ff,i at start,

    an offset b_i (sensor bias, ES and length errors at the start pose) and a gain g_i
    (payload, sensor gain, ES: an error that scales with the load), by exponentially
    weighted least squares (time constant ``window``) with a tare prior (b_i = the median
    raw residual of the first ``tare_time``) and a ridge prior on g_i. The fit is updated every
    ``update_every`` samples, and not at all while any cable's innovation y - e exceeds
    ``freeze_fraction`` dtau_adm (or is not finite): a contact that has made itself
    half-visible stops the learning of every cable, so it cannot be absorbed beyond
    that point. |e_i| <= ``max_error``. Why a contact cannot hide in it, and its
    bandwidth: docs/detection.md#model-error.

    Args:
        spec: :class:`EstimatorSpec`.
        m: number of cables.
        fs: sampling frequency [Hz].
    """

    SCALE = 10.0  # tension change of the gain regressor's unit [N]

    def __init__(self, spec: EstimatorSpec, m: int, fs: float) -> None:
        self.spec = spec
        self.m = int(m)
        n = int(spec.update_every)
        self._n = n
        self._lam = math.exp(-n / (fs * spec.window))  # forgetting per update
        self._w0 = spec.tare_weight * fs / n  # prior weights, in updates
        self._ridge = spec.gain_prior * fs / n
        self._inv_s = np.array(1.0 / self.SCALE)
        self._emax = np.array(float(spec.max_error))
        self._nemax = np.array(-float(spec.max_error))
        self._frac = np.array(float(spec.freeze_fraction))
        z = np.zeros
        self.b, self.g, self.c = z(m), z(m), z(m)
        self._S0, self._S1, self._S2, self._Y0, self._Y1 = z(m), z(m), z(m), z(m), z(m)
        self._d = z(m)
        self._tmp = z(m)
        self._tau = z(m)
        self._zero = np.array(0.0)
        self.estimate = z(m)  # the current e (m,) [N]
        self._count = 0
        self.started = False
        self.frozen_updates = 0  # updates skipped by the freeze since the start
        self.updates = 0
        self._tare_buf = z((max(1, round(spec.tare_time * fs)), m))
        self._tare_i = 0
        self.taring = False  # collecting the tare's samples (:meth:`tare`)

    def reset(self) -> None:
        """Forget everything; the next :meth:`start` tares again."""
        for a in (self.b, self.g, self.c, self._S0, self._S1, self._S2, self._Y0, self._Y1):
            a.fill(0.0)
        self.estimate.fill(0.0)
        self._count = 0
        self.started = False
        self.frozen_updates = 0
        self.updates = 0
        self._tare_i = 0
        self.taring = False

    def start(self, residual: np.ndarray, tau_ff: np.ndarray) -> None:
        """Start the tare: the offsets start at ``residual`` (m,) [N] (non-finite: 0),
        the gain regressor is centred on ``tau_ff`` (m,) [N]; then :meth:`tare` is fed
        the raw residual of every sample for ``tare_time``."""
        r = np.where(np.isfinite(residual), residual, 0.0)
        np.clip(r, self._nemax, self._emax, out=self.b)
        self.g.fill(0.0)
        np.copyto(self.c, np.where(np.isfinite(tau_ff), tau_ff, 0.0))
        self._S0.fill(self._w0)
        self._Y0[:] = self._w0 * self.b
        self._S1.fill(0.0)
        self._S2.fill(0.0)
        self._Y1.fill(0.0)
        self._count = 0
        self.started = True
        self._tare_i = 0
        self.taring = True

    def tare(self, residual: np.ndarray) -> None:
        """One sample of the tare: the raw residual (m,) [N] (non-finite: 0). The offsets
        are the median of the samples so far; after ``tare_time`` the tare is done and
        the fit starts from it."""
        buf = self._tare_buf
        i = self._tare_i
        np.copyto(buf[i], np.where(np.isfinite(residual), residual, 0.0))
        i += 1
        self._tare_i = i
        np.clip(np.median(buf[:i], axis=0), self._nemax, self._emax, out=self.b)
        self._Y0[:] = self._w0 * self.b
        if i == buf.shape[0]:
            self.taring = False
            self._count = 0

    def predict(self, tau_ff: np.ndarray) -> np.ndarray:
        """e (m,) [N] at tau_ff (m,) (the stored :attr:`estimate`, updated in place)."""
        d = np.subtract(tau_ff, self.c, out=self._d)
        np.multiply(d, self._inv_s, out=d)
        e = np.multiply(self.g, d, out=self.estimate)
        np.add(e, self.b, out=e)
        return np.clip(e, self._nemax, self._emax, out=e)

    def tension(self, tau_ff: np.ndarray) -> np.ndarray:
        """The tension of the thresholds, tau_ff + max(e, 0) (m,) [N], after
        :meth:`predict`: dtau_adm falls with the tension, so an estimated excess lowers
        the threshold to the true tension's, and a deficit never raises it."""
        t = np.maximum(self.estimate, self._zero, out=self._tau)
        return np.add(t, tau_ff, out=t)

    def learn(self, y: np.ndarray, innovation: np.ndarray, dtau_adm: np.ndarray) -> None:
        """Once per sample, after :meth:`predict`: every ``update_every`` samples, fit the
        filtered residual y (m,) [N] unless the innovation (m,) [N] of some cable is above
        freeze_fraction * dtau_adm (m,) [N] or not finite; not during the tare."""
        if self.taring:
            return
        self._count += 1
        if self._count < self._n:
            return
        self._count = 0
        lim = np.multiply(dtau_adm, self._frac, out=self._tmp)
        if not np.all(innovation <= lim) or not math.isfinite(float(y.sum())):
            self.frozen_updates += 1
            return
        self.updates += 1
        lam, d = self._lam, self._d
        S0, S1, S2, Y0, Y1 = self._S0, self._S1, self._S2, self._Y0, self._Y1
        S0 *= lam
        S0 += 1.0
        S1 *= lam
        S1 += d
        S2 *= lam
        S2 += d * d
        Y0 *= lam
        Y0 += y
        Y1 *= lam
        Y1 += d * y
        s2 = S2 + self._ridge
        det = S0 * s2 - S1 * S1
        np.divide(Y0 * s2 - S1 * Y1, det, out=self.b)
        np.divide(S0 * Y1 - S1 * Y0, det, out=self.g)


# ------------------------------------------------------------------------ filters
@dataclass(frozen=True)
class FilterSpec:
    """A tension-signal filter and decision rule.

    Attributes:
        name: label.
        kind: ``"butter"`` (Butterworth low-pass, scipy.signal.butter) or ``"none"``.
        order: filter order (``"butter"``).
        cutoff: -3 dB cut-off frequency [Hz] (``"butter"``).
        signal: ``"raw"`` filters tau_measured and compares it with tau_adm (the paper);
            ``"residual"`` filters tau_measured - tau_ff and compares it with dtau_adm.
        persistence: k, flag only after k consecutive samples above the threshold (>= 1).
        fs: sampling frequency [Hz].
        description: one line for tables.
        estimator: a :class:`EstimatorSpec`: estimate the slow model error online and
            subtract it from the filtered residual (``signal="residual"`` only); None:
            compare the filtered residual itself (docs/detection.md#model-error).
    """

    name: str
    kind: str = "butter"
    order: int = 5
    cutoff: float = 10.0
    signal: str = "raw"
    persistence: int = 1
    fs: float = 1000.0
    description: str = ""
    estimator: EstimatorSpec | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("butter", "none"):
            raise UnknownNameError("filter kind", self.kind, ("butter", "none"))
        if self.signal not in ("raw", "residual"):
            raise UnknownNameError("filter signal", self.signal, ("raw", "residual"))
        if not (isinstance(self.persistence, (int, np.integer)) and self.persistence >= 1):
            raise InputError(f"filter {self.name}: persistence must be an integer >= 1")
        if not (math.isfinite(self.fs) and self.fs > 0):
            raise InputError(f"filter {self.name}: fs must be > 0 [Hz], got {self.fs!r}")
        if self.estimator is not None:
            if not isinstance(self.estimator, EstimatorSpec):
                raise InputError(
                    f"filter {self.name}: estimator must be an EstimatorSpec or None, "
                    f"got {self.estimator!r}"
                )
            if self.signal != "residual":
                raise InputError(
                    f"filter {self.name}: a model-error estimator needs signal='residual'"
                )
        if self.kind == "butter":
            if not (isinstance(self.order, (int, np.integer)) and 1 <= self.order <= 12):
                raise InputError(f"filter {self.name}: order must be an integer in 1..12")
            if not (0 < self.cutoff < self.fs / 2):
                raise InputError(
                    f"filter {self.name}: cutoff must be in (0, fs/2) = (0, {self.fs / 2}) "
                    f"[Hz], got {self.cutoff!r}"
                )

    def sos(self) -> np.ndarray:
        """Second-order sections (n_sections, 6); (0, 6) for ``"none"``."""
        if self.kind == "none":
            return np.zeros((0, 6))
        from scipy import signal

        return signal.butter(self.order, self.cutoff, btype="low", fs=self.fs, output="sos")

    def dc_group_delay(self) -> float:
        """Group delay at zero frequency [s] (the lag behind a ramp, in steady state)."""
        if self.kind == "none":
            return 0.0
        from scipy import signal

        b, a = signal.sos2tf(self.sos())
        _, gd = signal.group_delay((b, a), w=np.array([1e-4]), fs=self.fs)
        return float(gd[0]) / self.fs

    def noise_gain(self) -> float:
        """sigma_out / sigma_in for white noise: sqrt(sum h_k^2) of the impulse response [-]."""
        if self.kind == "none":
            return 1.0
        from scipy import signal

        n = int(max(20.0 * self.fs / self.cutoff, 1000))
        imp = np.zeros(n)
        imp[0] = 1.0
        h = signal.sosfilt(self.sos(), imp)
        return float(np.sqrt(np.sum(h * h)))

    def with_(self, **changes: Any) -> FilterSpec:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


FILTERS: dict[str, FilterSpec] = {
    "paper": FilterSpec(
        "paper", "butter", 5, 10.0, "raw", 1, description="paper: Butterworth 5 @ 10 Hz on tau_m"
    ),
    "residual": FilterSpec(
        "residual",
        "butter",
        5,
        10.0,
        "residual",
        1,
        description="Butterworth 5 @ 10 Hz on tau_m - tau_ff",
    ),
    "matched": FilterSpec(
        "matched",
        "butter",
        2,
        9.0,
        "residual",
        1,
        description="Butterworth 2 @ 9 Hz on tau_m - tau_ff (paper's noise gain)",
    ),
    "fast": FilterSpec(
        "fast",
        "butter",
        2,
        30.0,
        "residual",
        3,
        description="Butterworth 2 @ 30 Hz on tau_m - tau_ff, 3 samples persistence",
    ),
    "none": FilterSpec(
        "none", "none", 0, 0.0, "residual", 1, description="unfiltered tau_m - tau_ff"
    ),
    "tolerant": FilterSpec(
        "tolerant",
        "butter",
        2,
        30.0,
        "residual",
        3,
        description="fast, minus an online estimate of the slow model error",
        estimator=EstimatorSpec(),
    ),
}


def filter_spec(spec: str | FilterSpec, persistence: int | None = None) -> FilterSpec:
    """Resolve a filter name (:data:`FILTERS`) or spec; optionally override persistence."""
    if isinstance(spec, FilterSpec):
        out = spec
    elif isinstance(spec, str):
        if spec not in FILTERS:
            raise UnknownNameError("filter", spec, tuple(FILTERS))
        out = FILTERS[spec]
    else:
        raise InputError(f"filter: expected a name or a FilterSpec, got {spec!r}")
    if persistence is not None:
        out = out.with_(persistence=persistence)
    return out


class SosBank:
    """m copies of one SOS filter, advanced one sample at a time for all m at once.

    The sections run in transposed direct form II (the form of scipy.signal.sosfilt,
    whose ``zi`` layout the state uses): for a section (b0, b1, b2, 1, a1, a2)

        y = b0 u + z1,   z1' = b1 u - a1 y + z2,   z2' = b2 u - a2 y.

    The cascade is one linear system s' = A s + B u, y = C s + D u of order 2 n_sections;
    the step is one matrix product ``[s', y] = [s, u] @ M`` on an (m, 2 n + 1) array,
    alternating between two buffers so that nothing is copied or allocated.

    Args:
        sos: (n_sections, 6) second-order sections (a0 = 1).
        m: number of channels (cables).
    """

    def __init__(self, sos: np.ndarray, m: int) -> None:
        sos = np.asarray(sos, dtype=float).reshape(-1, 6)
        if np.any(np.abs(sos[:, 3] - 1.0) > 1e-12):
            raise InputError("SosBank: second-order sections must have a0 = 1")
        self.sos = sos
        self.m = int(m)
        a_mat, b_vec, c_vec, d = self._state_space(sos)
        n = a_mat.shape[0]
        self.order = n
        self.A, self.B, self.C, self.D = a_mat, b_vec, c_vec, d
        mm = np.zeros((n + 1, n + 1))
        mm[:n, :n] = a_mat.T
        mm[n, :n] = b_vec
        mm[:n, n] = c_vec
        mm[n, n] = d
        self._M = mm
        # steady state for a unit constant input: s* = (I - A)^-1 B
        self._s_unit = np.linalg.solve(np.eye(n) - a_mat, b_vec) if n else np.zeros(0)
        self._buf = (np.zeros((self.m, n + 1)), np.zeros((self.m, n + 1)))
        self._u = (self._buf[0][:, n], self._buf[1][:, n])  # input slot views
        self._k = 0
        self.started = False

    @staticmethod
    def _state_space(sos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        n = 2 * sos.shape[0]
        a_mat = np.zeros((n, n))
        b_vec = np.zeros(n)
        c_vec = np.zeros(n)
        d = 1.0
        # series composition: section j is fed by the output of sections < j
        for j, (b0, b1, b2, _, a1, a2) in enumerate(sos):
            r = 2 * j
            aj = np.array([[-a1, 1.0], [-a2, 0.0]])
            bj = np.array([b1 - a1 * b0, b2 - a2 * b0])
            # u_j = C_prev s + D_prev u  (C_prev = c_vec, D_prev = d so far)
            a_mat[r : r + 2, r : r + 2] = aj
            a_mat[r : r + 2, :r] = np.outer(bj, c_vec[:r])
            b_vec[r : r + 2] = bj * d
            # y_j = z1_j + b0 u_j
            c_new = b0 * c_vec
            c_new[r] = 1.0
            c_vec = c_new
            d = b0 * d
        return a_mat, b_vec, c_vec, float(d)

    def reset(self) -> None:
        """Forget the state; the next :meth:`step` starts in steady state at its input."""
        self._buf[0].fill(0.0)
        self._buf[1].fill(0.0)
        self._k = 0
        self.started = False

    def initialize(self, u0: np.ndarray) -> None:
        """Set the state to the steady state for the constant input u0 (m,)."""
        n = self.order
        buf = self._buf[self._k]
        buf[:, :n] = np.asarray(u0, dtype=float)[:, None] * self._s_unit[None, :]
        self.started = True

    @property
    def state(self) -> np.ndarray:
        """Current state (m, 2 n_sections), in scipy's zi order (section, z1/z2); a copy."""
        return self._buf[self._k][:, : self.order].copy()

    def input_slot(self) -> np.ndarray:
        """The (m,) view where the next input must be written before :meth:`advance`."""
        return self._u[self._k]

    def advance(self) -> np.ndarray:
        """Advance one sample using the input in :meth:`input_slot`; returns y (m,).

        The returned array is a view into an internal buffer, valid until the next
        call's input is written.
        """
        k = self._k
        if not self.started:
            self.initialize(self._u[k])
        src, dst = self._buf[k], self._buf[1 - k]
        np.dot(src, self._M, out=dst)
        self._k = 1 - k
        return self._u[1 - k]  # the output sits in the slot the next input overwrites

    def step(self, u: np.ndarray) -> np.ndarray:
        """Filter one sample u (m,) of every channel; returns y (m,) (a fresh copy)."""
        np.copyto(self.input_slot(), u)
        return self.advance().copy()

    def filter(self, u: np.ndarray, u0: np.ndarray | None = None) -> np.ndarray:
        """Offline equivalent of :meth:`step` over u (T, m) from a reset state (scipy),
        or from the steady state of the constant input ``u0`` (m,) (:meth:`initialize`)."""
        from scipy import signal

        u = np.asarray(u, dtype=float)
        if self.sos.shape[0] == 0:
            return u.copy()
        start = u[0] if u0 is None else np.asarray(u0, dtype=float)
        zi = signal.sosfilt_zi(self.sos)[:, :, None] * start[None, None, :]
        y, _ = signal.sosfilt(self.sos, u, axis=0, zi=zi)
        return y


# --------------------------------------------------------------------- thresholds
class ThresholdTable:
    """dtau_adm(tau) per cable as a fine, conservative lookup table (one gather per call).

    Built once from :func:`cdpr_ws.collision.admissible_tension_increase` (the exact model
    or the paper's closed form) at ``step`` spacing, interpolated linearly (lowered by the
    largest chord error measured at the segment mid-points, as dtau_adm is convex in tau)
    onto a fine grid of ``fine_step`` cells. Cell j covers [j h, (j + 1) h) and holds the
    value at its right end: dtau_adm decreases with tau, so the table never exceeds the
    model, and it lies below it by at most h |d dtau_adm / d tau| + the chord error
    (``max_error``). Safe ends: a tension below 0 or NaN uses tau = 0; a tension at or
    above ``tau_max`` gets dtau_adm = 0 (the threshold is then tau_ff itself).

    Args:
        m: number of cables.
        f_adm: admissible contact force [N].
        es: stiffness product ES [N].
        contact: see :func:`cdpr_ws.collision.admissible_tension_increase`; per-cable
            ranges broadcast over the m cables.
        tau_max: upper end of the table [N].
        step: spacing of the model evaluations [N].
        fine_step: spacing of the lookup cells [N].
    """

    def __init__(
        self,
        m: int,
        f_adm: float,
        es: float,
        contact: Any = "mid",
        tau_max: float = 200.0,
        step: float = 0.25,
        fine_step: float = 0.01,
    ) -> None:
        if not (math.isfinite(tau_max) and tau_max > 0):
            raise InputError(f"ThresholdTable: tau_max must be > 0 [N], got {tau_max!r}")
        if not (math.isfinite(step) and 0 < step <= tau_max / 4):
            raise InputError(f"ThresholdTable: step must be in (0, tau_max/4] [N], got {step!r}")
        if not (math.isfinite(fine_step) and 0 < fine_step <= step):
            raise InputError(
                f"ThresholdTable: fine_step must be in (0, step] [N], got {fine_step!r}"
            )
        self.m = int(m)
        self.f_adm = float(f_adm)
        self.es = float(es)
        self.contact = contact
        n = math.ceil(tau_max / step) + 1  # model nodes 0 .. n-1
        grid = np.arange(n) * step
        vals = admissible_tension_increase(grid[:, None], f_adm, es, contact)
        vals = np.array(np.broadcast_to(vals, (n, self.m)), dtype=float).T  # (m, n)
        mids = 0.5 * (grid[:-1] + grid[1:])
        true_mid = admissible_tension_increase(mids[:, None], f_adm, es, contact)
        true_mid = np.array(np.broadcast_to(true_mid, (n - 1, self.m)), dtype=float).T
        finite = np.isfinite(vals).all(axis=1)
        with np.errstate(invalid="ignore"):
            err = np.where(finite[:, None], 0.5 * (vals[:, :-1] + vals[:, 1:]) - true_mid, 0.0)
        lower = np.maximum(np.max(err, axis=1), 0.0)  # per cable [N]
        self.tau_max = float(grid[-1])
        nf = round(self.tau_max / fine_step)  # cells 0 .. nf-1, then one "beyond" cell
        self.fine_step = self.tau_max / nf
        right = (np.arange(nf) + 1) * self.fine_step
        table = np.empty((self.m, nf + 1))
        for i in range(self.m):  # build time only (m interpolations)
            if finite[i]:
                table[i, :nf] = np.maximum(np.interp(right, grid, vals[i]) - lower[i], 0.0)
                table[i, nf] = 0.0
            else:
                table[i, :] = np.inf
        self.values = table
        with np.errstate(invalid="ignore"):  # rows of unreachable cables are inf
            slope = np.where(finite[:, None], np.abs(np.diff(vals, axis=1)) / step, 0.0)
        self.max_error = float(np.max(slope) * self.fine_step + np.max(np.abs(err)))  # [N]
        self._V = np.ascontiguousarray(table).ravel()
        self._offsets = np.arange(self.m, dtype=np.intp) * (nf + 1)
        self._s_max = float(nf)
        self._inv_step = 1.0 / self.fine_step
        self._s_max_0d = np.array(self._s_max)
        self._inv_step_0d = np.array(self._inv_step)
        self._zero_0d = np.array(0.0)
        self._s = np.zeros(self.m)
        self._j = np.zeros(self.m, dtype=np.intp)

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        """dtau_adm at tensions tau (m,) [N] (a fresh array)."""
        s, j = self._s, self._j
        np.multiply(tau, self._inv_step_0d, out=s)
        np.fmax(s, self._zero_0d, out=s)  # NaN -> 0
        np.fmin(s, self._s_max_0d, out=s)  # >= tau_max (and inf) -> the "beyond" cell
        j[...] = s  # floor (s >= 0)
        j += self._offsets
        return self._V[j]

    def batch(self, tau: np.ndarray) -> np.ndarray:
        """dtau_adm at tensions tau (T, m) [N] (same arithmetic as __call__)."""
        tau = np.asarray(tau, dtype=float)
        s = np.fmin(np.fmax(tau * self._inv_step, 0.0), self._s_max)
        return self._V[s.astype(np.intp) + self._offsets]


# ----------------------------------------------------------------------- detector
class DetectionStep(NamedTuple):
    """What :meth:`CollisionDetector.update` returns.

    Attributes:
        flags: (m,) bool, latched per-cable collision flags (v_col of Algorithm 1).
        t_col: time of the first detection [s] (NaN while none).
    """

    flags: np.ndarray
    t_col: float

    @property
    def collided(self) -> bool:
        """True once any cable has been flagged."""
        return not math.isnan(self.t_col)


@dataclass(frozen=True)
class DetectionTrace:
    """Offline run of a detector over T samples (:meth:`CollisionDetector.run`).

    Attributes:
        t: sample times (T,) [s].
        value: the filtered decision value (T, m) [N]: the filtered tension minus tau_ff
            (``raw`` filters) or the filtered residual (``residual`` filters).
        delta_tau_adm: dtau_adm(tau_ff) (T, m) [N].
        threshold: tau_adm = tau_ff + dtau_adm (T, m) [N].
        above: value above dtau_adm (or not finite) (T, m).
        fire: above for k consecutive samples (persistence), (T, m).
        flags: latched flags (T, m).
        t_detect: first detection time per cable (m,) [s], NaN if none.
        t_col: first detection time over all cables [s], NaN if none.
    """

    t: np.ndarray
    value: np.ndarray
    delta_tau_adm: np.ndarray
    threshold: np.ndarray
    above: np.ndarray
    fire: np.ndarray
    flags: np.ndarray
    t_detect: np.ndarray
    t_col: float


def _run_length(above: np.ndarray) -> np.ndarray:
    """Number of consecutive True values ending at each sample, along axis 0."""
    c = np.cumsum(above, axis=0, dtype=np.int64)
    reset = np.where(above, 0, c)
    return c - np.maximum.accumulate(reset, axis=0)


def _first_time(mask: np.ndarray, t: np.ndarray) -> np.ndarray:
    """First t where mask (T, m) is True per column; NaN where never."""
    any_ = mask.any(axis=0)
    idx = np.argmax(mask, axis=0)
    return np.where(any_, t[idx], np.nan)


def _trace(t, value, dt_adm, tau_ff, above, fire) -> DetectionTrace:
    """The :class:`DetectionTrace` of a run: latched flags, each cable's first firing
    time [s] and the first of them (NaN when none fires)."""
    flags = np.logical_or.accumulate(fire, axis=0)
    t_detect = _first_time(fire, t)
    t_col = float(np.nanmin(t_detect)) if np.any(np.isfinite(t_detect)) else math.nan
    return DetectionTrace(
        t=t,
        value=value,
        delta_tau_adm=dt_adm,
        threshold=tau_ff + dt_adm,
        above=above,
        fire=fire,
        flags=flags,
        t_detect=t_detect,
        t_col=t_col,
    )


class CollisionDetector:
    """Per-cable collision detector for a fixed-rate loop (paper Algorithm 1, all m cables).

    Args:
        m: number of cables.
        f_adm: admissible contact force [N].
        es: stiffness product ES [N].
        filter: a name in :data:`FILTERS` or a :class:`FilterSpec`.
        contact: contact model for dtau_adm: ``"mid"`` (paper), a fraction,
            ``(x_min, x_max)`` (scalars or (m,) arrays) or a
            :class:`~cdpr_ws.collision.ContactRanges` (one pose or its ``union()``).
        persistence: override the filter's k (consecutive samples above threshold).
        tau_max: upper end of the threshold table [N].
        table_step: threshold table spacing [N].

    Use :meth:`from_robot` to take m, ES and f_adm from a robot. Then call
    :meth:`update` once per period; inputs must be (m,) float arrays (not checked on the
    hot path). A non-finite input or threshold flags its cable (fail-safe).

    Start-up: after construction and :meth:`reset` the filter starts in the steady
    state of the *model*, tau_ff of the first sample (0 for a residual filter), not of
    the first measurement: a spike on the first sample is then one filtered sample, not a
    permanent offset of the filter's start, and a contact present at start is seen.
    :meth:`rearm` starts from the next measurement instead (the controller's re-arm
    during a release, where the measurement is known to differ from tau_ff).
    docs/detection.md#start-up.
    """

    def __init__(
        self,
        m: int,
        f_adm: float,
        es: float,
        *,
        filter: str | FilterSpec = "paper",
        contact: Any = "mid",
        persistence: int | None = None,
        tau_max: float = 200.0,
        table_step: float = 0.25,
    ) -> None:
        if not (isinstance(m, (int, np.integer)) and m >= 1):
            raise InputError(f"CollisionDetector: m must be an integer >= 1, got {m!r}")
        self.m = int(m)
        self.spec = filter_spec(filter, persistence)
        self._tau_max = float(tau_max)
        self._table_step = float(table_step)
        self.table = ThresholdTable(self.m, f_adm, es, contact, tau_max, table_step)
        self.bank = SosBank(self.spec.sos(), self.m)
        self._residual = self.spec.signal == "residual"
        est = self.spec.estimator
        self.estimator = None if est is None else ModelErrorEstimator(est, self.m, self.spec.fs)
        self._k = int(self.spec.persistence)
        self._k_0d = np.array(self._k, dtype=np.int64)
        self._one_0d = np.array(1, dtype=np.int64)
        self._izero_0d = np.array(0, dtype=np.int64)
        self._value = np.zeros(self.m)
        self._le = np.zeros(self.m, dtype=bool)
        self._count = np.zeros(self.m, dtype=np.int64)
        self._fire_not = np.ones(self.m, dtype=bool)
        self._ok = np.ones(self.m, dtype=bool)  # not (yet) flagged
        self._t_col = math.nan
        self._detected = False
        self._start_from_measurement = False
        self._below = self._fire_not
        self._last_value = self._value
        self._last_dt_adm = np.zeros(self.m)

    # ------------------------------------------------------------ construction
    @classmethod
    def from_robot(
        cls,
        robot: Robot,
        *,
        f_adm: float | None = None,
        es: float | None = None,
        filter: str | FilterSpec = "paper",
        contact: Any = "mid",
        persistence: int | None = None,
        tau_max: float | None = None,
        table_step: float = 0.25,
    ) -> CollisionDetector:
        """A detector for a robot's m cables.

        Args:
            robot: the robot.
            f_adm: admissible force [N]; default :func:`admissible_force` with the
                robot's cable diameter (19.95 N for CRAFT).
            es: stiffness product [N]; default ``robot.cable.es_calibrated``.
            filter, contact, persistence, table_step: see the class.
            tau_max: threshold-table range [N]; default 2 max(t_max) (200 N if t_max is
                infinite).
        """
        if f_adm is None:
            f_adm = admissible_force(cable_diameter=robot.cable.diameter)
        if es is None:
            es = robot.cable.es_calibrated
        if tau_max is None:
            tm = robot.t_max[np.isfinite(robot.t_max)]
            tau_max = 2.0 * float(tm.max()) if tm.size else 200.0
        return cls(
            robot.m,
            f_adm,
            es,
            filter=filter,
            contact=contact,
            persistence=persistence,
            tau_max=tau_max,
            table_step=table_step,
        )

    @property
    def f_adm(self) -> float:
        """Admissible contact force [N]."""
        return self.table.f_adm

    @property
    def es(self) -> float:
        """Stiffness product ES [N]."""
        return self.table.es

    @property
    def contact(self) -> Any:
        """The contact model of the thresholds."""
        return self.table.contact

    def configure(
        self, *, f_adm: float | None = None, es: float | None = None, contact: Any = None
    ) -> None:
        """Rebuild the threshold table (e.g. new contact ranges at a new pose).

        Takes some tens of milliseconds for the exact model (docs/benchmarks.md): call it
        outside the hard real-time path or at a lower rate. Filter state is kept.
        """
        self.table = ThresholdTable(
            self.m,
            self.f_adm if f_adm is None else f_adm,
            self.es if es is None else es,
            self.contact if contact is None else contact,
            self._tau_max,
            self._table_step,
        )

    # -------------------------------------------------------------- streaming
    def reset(self) -> None:
        """Clear filter state, persistence counters, flags and the detection time; the
        filter starts from the next tau_ff (class docstring, "Start-up")."""
        self.bank.reset()
        if self.estimator is not None:
            self.estimator.reset()
        self._count.fill(0)
        self._ok.fill(True)
        self._fire_not.fill(True)
        self._t_col = math.nan
        self._detected = False
        self._start_from_measurement = False

    def rearm(self) -> None:
        """:meth:`reset`, but the filter starts from the next measurement: for a re-arm
        while the measured tensions are known to differ from tau_ff (a release's
        redistribution, which the plant follows with a lag)."""
        self.reset()
        self._start_from_measurement = True

    def update(self, tau_measured: np.ndarray, tau_ff: np.ndarray, t: float) -> DetectionStep:
        """Process one sample of every cable.

        Args:
            tau_measured: measured tensions (m,) [N].
            tau_ff: feed-forward (model) tensions (m,) [N].
            t: time of the sample [s].

        Returns:
            :class:`DetectionStep` (latched flags (m,) copy, first detection time).
        """
        # SosBank.advance() and ThresholdTable.__call__, inlined: this runs every period
        bank = self.bank
        k = bank._k
        slot = bank._u[k]
        if not bank.started:
            self._initialize(tau_measured, tau_ff)
        if self._residual:
            np.subtract(tau_measured, tau_ff, out=slot)
        else:
            np.copyto(slot, tau_measured)
        np.dot(bank._buf[k], bank._M, out=bank._buf[1 - k])
        bank._k = 1 - k
        value = bank._u[1 - k]
        est = self.estimator
        tau_ref = tau_ff
        if est is not None:
            if est.taring:  # slot still holds this sample's raw residual
                est.tare(slot)
            filtered = value
            value = np.subtract(filtered, est.predict(tau_ff), out=self._value)
            if est.spec.threshold_at_estimate:
                tau_ref = est.tension(tau_ff)
        elif not self._residual:
            value = np.subtract(value, tau_ff, out=self._value)
        table = self.table
        s, j = table._s, table._j
        # scalar operands are 0-d arrays: a Python float costs ~0.5 us more per call
        np.multiply(tau_ref, table._inv_step_0d, out=s)
        np.fmax(s, table._zero_0d, out=s)  # NaN -> 0
        np.fmin(s, table._s_max_0d, out=s)
        j[...] = s
        j += table._offsets
        # below = value <= dtau_adm; NaN (sensor fault, infeasible tau_ff) is not below
        dt_adm = table._V[j]
        below = np.less_equal(value, dt_adm, out=self._le)
        if est is not None:
            est.learn(filtered, value, dt_adm)
        if self._k > 1:
            cnt = self._count
            np.add(cnt, self._one_0d, out=cnt)
            np.copyto(cnt, self._izero_0d, where=below)
            below = np.less(cnt, self._k_0d, out=self._fire_not)
        self._below = below
        self._last_value = value
        self._last_dt_adm = dt_adm
        ok = np.logical_and(self._ok, below, out=self._ok)
        if not self._detected and np.count_nonzero(below) < self.m:
            self._detected = True
            self._t_col = float(t)
        return DetectionStep(np.logical_not(ok), self._t_col)

    def _initialize(self, tau_measured: np.ndarray, tau_ff: np.ndarray) -> None:
        """The filter's start (class docstring): the steady state of tau_ff (0 for a
        residual), or of the measurement after :meth:`rearm`."""
        if self._start_from_measurement:
            u0 = tau_measured - tau_ff if self._residual else tau_measured
        else:
            u0 = np.zeros(self.m) if self._residual else tau_ff
        self.bank.initialize(np.asarray(u0, dtype=float))
        if self.estimator is not None:
            self.estimator.start(tau_measured - tau_ff, tau_ff)

    @property
    def flags(self) -> np.ndarray:
        """Latched flags (m,) (copy)."""
        return np.logical_not(self._ok)

    @property
    def below(self) -> np.ndarray:
        """(m,) bool: not firing at the last :meth:`update` (the unlatched decision,
        persistence applied). An internal array, valid until the next update."""
        return self._below

    @property
    def value(self) -> np.ndarray:
        """(m,) the decision value of the last :meth:`update` [N]: the filtered residual
        minus the model-error estimate (``tolerant``), the filtered residual, or the
        filtered tension minus tau_ff. An internal array, valid until the next update."""
        return self._last_value

    @property
    def delta_tau_adm(self) -> np.ndarray:
        """(m,) dtau_adm of the last :meth:`update` [N] (internal array, as :attr:`value`)."""
        return self._last_dt_adm

    @property
    def t_col(self) -> float:
        """First detection time [s], NaN while none."""
        return self._t_col

    def threshold_at(self, tau_ff: Any) -> np.ndarray:
        """tau_adm = tau_ff + dtau_adm(tau_ff) of this detector's table, (..., m) [N]."""
        tau_ff = np.asarray(tau_ff, dtype=float)
        if tau_ff.shape == (self.m,):  # one sample (a stop's start): the streaming lookup
            return tau_ff + self.table(tau_ff)
        return tau_ff + self.table.batch(np.atleast_2d(tau_ff)).reshape(tau_ff.shape)

    # ---------------------------------------------------------------- offline
    def run(self, tau_measured: Any, tau_ff: Any, t: Any) -> DetectionTrace:
        """Run a fresh copy of this detector over whole signals (same result as update()
        after :meth:`reset`).

        Vectorised over time with scipy.signal.sosfilt; the streaming state of ``self``
        is neither used nor changed.

        Args:
            tau_measured: (T, m) [N].
            tau_ff: (T, m) [N].
            t: (T,) [s].
        """
        tau_m = np.asarray(tau_measured, dtype=float)
        tau_ff = np.asarray(tau_ff, dtype=float)
        t = np.asarray(t, dtype=float)
        if tau_m.ndim != 2 or tau_m.shape[1] != self.m or tau_ff.shape != tau_m.shape:
            raise InputError(
                f"run: tau_measured and tau_ff must both be (T, {self.m}), "
                f"got {tau_m.shape} and {tau_ff.shape}"
            )
        if t.shape != (tau_m.shape[0],):
            raise InputError(f"run: t must be ({tau_m.shape[0]},), got {t.shape}")
        if self.estimator is not None:
            return self._run_streaming(tau_m, tau_ff, t)
        u = tau_m - tau_ff if self._residual else tau_m
        y = self.bank.filter(u, np.zeros(self.m) if self._residual else tau_ff[0])
        value = y if self._residual else y - tau_ff
        dt_adm = self.table.batch(tau_ff)
        above = ~(value <= dt_adm)
        fire = _run_length(above) >= self._k if self._k > 1 else above
        return _trace(t, value, dt_adm, tau_ff, above, fire)

    def _run_streaming(self, tau_m: np.ndarray, tau_ff: np.ndarray, t: np.ndarray):
        """run() of a detector with a model-error estimate: its freeze makes the decision
        sequential, so a fresh copy is stepped sample by sample (same arithmetic as
        update())."""
        det = CollisionDetector(
            self.m,
            self.f_adm,
            self.es,
            filter=self.spec,
            contact=self.contact,
            tau_max=self._tau_max,
            table_step=self._table_step,
        )
        det.table = self.table
        n = tau_m.shape[0]
        value = np.empty((n, self.m))
        above = np.empty((n, self.m), dtype=bool)
        fire = np.empty((n, self.m), dtype=bool)
        spec = self.spec.estimator
        dt_adm = np.empty((n, self.m))
        for i in range(n):
            det.update(tau_m[i], tau_ff[i], float(t[i]))
            value[i] = det._value
            ref = det.estimator.tension(tau_ff[i]) if spec.threshold_at_estimate else tau_ff[i]
            dt_adm[i] = det.table(ref)
            above[i] = ~det._le
            fire[i] = ~det._fire_not if det._k > 1 else above[i]
        return _trace(t, value, dt_adm, tau_ff, above, fire)


# ---------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class DetectionEvaluation:
    """Offline evaluation of a detector against the true tensions.

    Per-cable arrays are (m,), cable i at index i - 1. Times in [s].

    Attributes:
        t_cross_true: first time tau_true > tau_adm (the true threshold crossing).
        t_cross_measured: first time the raw tau_measured > tau_adm (the paper's
            reference event, section 5.2).
        t_detect: first detection time.
        reaction_time: t_detect - t_cross_true (NaN unless both exist); negative when the
            flag came early (noise), see ``false_alarm``.
        reaction_time_measured: t_detect - t_cross_measured.
        detected: a flag was raised.
        missed: the true tension crossed the threshold but no flag was raised.
        false_alarm: flagged although the true tension had not crossed the threshold by
            then (never, or later).
        false_alarm_events: rising edges of the (unlatched) detector output with the true
            tension at or below the threshold during the preceding ``window`` seconds.
        duration: signal duration [s].
        window: the window of ``false_alarm_events`` [s].
        t_col: first detection over all cables, NaN if none.
        trace: the detector run.
    """

    t_cross_true: np.ndarray
    t_cross_measured: np.ndarray
    t_detect: np.ndarray
    reaction_time: np.ndarray
    reaction_time_measured: np.ndarray
    detected: np.ndarray
    missed: np.ndarray
    false_alarm: np.ndarray
    false_alarm_events: np.ndarray
    duration: float
    window: float
    t_col: float
    trace: DetectionTrace = field(repr=False)

    @property
    def false_alarm_rate(self) -> float:
        """False-alarm events per second over all cables [1/s]."""
        return float(np.sum(self.false_alarm_events)) / self.duration if self.duration else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary; cables numbered 1..m."""
        return {
            "cables": list(range(1, len(self.t_detect) + 1)),
            "t_cross_true": self.t_cross_true.tolist(),
            "t_cross_measured": self.t_cross_measured.tolist(),
            "t_detect": self.t_detect.tolist(),
            "reaction_time": self.reaction_time.tolist(),
            "reaction_time_measured": self.reaction_time_measured.tolist(),
            "detected": self.detected.tolist(),
            "missed": self.missed.tolist(),
            "false_alarm": self.false_alarm.tolist(),
            "false_alarm_events": self.false_alarm_events.tolist(),
            "false_alarm_rate": self.false_alarm_rate,
            "duration": self.duration,
            "t_col": self.t_col,
        }


def evaluate_detection(
    t: Any,
    tau_true: Any,
    tau_measured: Any,
    tau_ff: Any,
    detector: CollisionDetector | None = None,
    *,
    f_adm: float | None = None,
    es: float | None = None,
    filter: str | FilterSpec = "paper",
    contact: Any = "mid",
    persistence: int | None = None,
    window: float = 0.25,
) -> DetectionEvaluation:
    """Detection time, reaction time and false alarms of a detector on recorded signals.

    The true threshold crossing uses the detector's own threshold tau_adm(tau_ff) applied
    to the noise-free ``tau_true``; the reaction time is measured from it to the flag
    (paper section 5.2, with the true rather than the measured crossing).

    Args:
        t: sample times (T,) [s].
        tau_true: noise-free cable tensions (T, m) [N] (simulation ground truth).
        tau_measured: measured tensions (T, m) [N].
        tau_ff: feed-forward tensions (T, m) [N].
        detector: the detector to evaluate (run offline from a reset state); if None,
            one is built from f_adm, es (both required), filter, contact, persistence.
        window: look-back of a false-alarm event [s].

    Returns:
        :class:`DetectionEvaluation`.
    """
    tau_true = np.asarray(tau_true, dtype=float)
    t = np.asarray(t, dtype=float)
    if detector is None:
        if f_adm is None or es is None:
            raise InputError("evaluate_detection: give a detector, or f_adm and es")
        if tau_true.ndim != 2:
            raise InputError(f"evaluate_detection: tau_true must be (T, m), got {tau_true.shape}")
        detector = CollisionDetector(
            tau_true.shape[1],
            f_adm,
            es,
            filter=filter,
            contact=contact,
            persistence=persistence,
        )
    trace = detector.run(tau_measured, tau_ff, t)
    if tau_true.shape != trace.threshold.shape:
        raise InputError(
            f"evaluate_detection: tau_true must be {trace.threshold.shape}, got {tau_true.shape}"
        )
    true_above = tau_true > trace.threshold
    meas_above = np.asarray(tau_measured, dtype=float) > trace.threshold
    t_true = _first_time(true_above, t)
    t_meas = _first_time(meas_above, t)
    t_det = trace.t_detect
    detected = np.isfinite(t_det)
    missed = np.isfinite(t_true) & ~detected
    false_alarm = detected & ~(t_true <= t_det)
    # false-alarm events: rising edges of fire with no true excursion in the window
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    w = max(round(window / dt), 0) + 1
    c = np.cumsum(np.vstack([np.zeros((1, true_above.shape[1])), true_above]), axis=0)
    n = true_above.shape[0]
    hi = np.arange(1, n + 1)
    lo = np.maximum(hi - w, 0)
    recent = (c[hi] - c[lo]) > 0  # a true excursion within the last w samples
    fire = trace.fire
    rising = fire & ~np.vstack([np.zeros((1, fire.shape[1]), dtype=bool), fire[:-1]])
    fa_events = np.sum(rising & ~recent, axis=0)
    duration = float(t[-1] - t[0] + dt) if t.size else 0.0
    return DetectionEvaluation(
        t_cross_true=t_true,
        t_cross_measured=t_meas,
        t_detect=t_det,
        reaction_time=t_det - t_true,
        reaction_time_measured=t_det - t_meas,
        detected=detected,
        missed=missed,
        false_alarm=false_alarm,
        false_alarm_events=fa_events,
        duration=duration,
        window=float(window),
        t_col=trace.t_col,
        trace=trace,
    )
