"""CasADi symbolic statics of a CDPR, compiled once per robot, evaluated in batches.

Pose convention (used everywhere in cdpr_ws, see docs/conventions.md):
    ``x = (x, y, z, roll, pitch, yaw)`` [m, m, m, rad, rad, rad]. The platform
    orientation is ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``: roll about the base x
    axis first, then pitch about the base y axis, then yaw about the base z axis
    (extrinsic X-Y-Z, equivalently intrinsic Z-Y'-X'').

Symbols (paper section 3.1):
    * ``l_i = a_i - p - R b_i``: vector from the platform anchor B_i to the exit point
      A_i [m]; its norm is the cable length [m];
    * ``u_i = l_i / |l_i|``: unit vector from B_i towards A_i;
    * with a swivelling pulley (``robot.pulleys``, docs/workspace.md#pulleys) the cable
      leaves the pulley at the tangent point C_i, the length is ``r_i beta_i + |C_i - B_i|``
      (wrapped arc plus free segment) and ``u_i`` points from B_i towards C_i
      (:func:`pulley_geometry`);
    * ``W``: wrench matrix (6 x m), column i is ``[u_i; (R b_i) x u_i]`` (moments about
      the platform origin P, expressed in the base frame);
    * ``w_g``: gravity wrench on the platform (6,), ``[m g; (R c) x m g]`` with
      ``g = (0, 0, -gravity)`` and ``c`` the centre of mass in the platform frame;
    * statics: ``W tau + w_ext = 0``.

Numeric evaluation goes through ``casadi.Function.buffer()`` of a mapped function, so
there is one C call per chunk of poses and no per-pose Python loop or DM conversion.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from . import statics_kernel
from .errors import CdprWarning, InputError
from .io import atomic_path
from .robot import Robot
from .rotation import rotation_matrix

__all__ = [
    "PARAM_LAYOUT",
    "PULLEY_PARAM_LAYOUT",
    "CodegenWarning",
    "Model",
    "ParametricModel",
    "Statics",
    "as_poses",
    "compile_c_source",
    "compile_or_keep",
    "get_model",
    "get_parametric_model",
    "pulley_frames",
    "pulley_geometry",
    "robot_parameters",
    "rotation_matrix",
    "use_parametric_model",
]

CHUNK = 2048  # poses per mapped call


def _rotation_sym(roll: ca.SX, pitch: ca.SX, yaw: ca.SX) -> ca.SX:
    rx = ca.vertcat(
        ca.horzcat(1, 0, 0),
        ca.horzcat(0, ca.cos(roll), -ca.sin(roll)),
        ca.horzcat(0, ca.sin(roll), ca.cos(roll)),
    )
    ry = ca.vertcat(
        ca.horzcat(ca.cos(pitch), 0, ca.sin(pitch)),
        ca.horzcat(0, 1, 0),
        ca.horzcat(-ca.sin(pitch), 0, ca.cos(pitch)),
    )
    rz = ca.vertcat(
        ca.horzcat(ca.cos(yaw), -ca.sin(yaw), 0),
        ca.horzcat(ca.sin(yaw), ca.cos(yaw), 0),
        ca.horzcat(0, 0, 1),
    )
    return rz @ ry @ rx


def as_poses(poses: object, *, name: str = "poses") -> np.ndarray:
    """Validate and convert poses to a C-contiguous float array of shape (N, 6).

    A single pose of shape (6,) becomes (1, 6).
    """
    try:
        arr = np.array(poses, dtype=float, order="C")
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected numbers, got {poses!r}") from err
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise InputError(
            f"{name}: expected shape (N, 6) or (6,) "
            f"(x, y, z, roll, pitch, yaw), got {np.shape(poses)}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.nonzero(~np.all(np.isfinite(arr), axis=1))[0][0])
        raise InputError(f"{name}: pose {bad} is not finite: {arr[bad].tolist()}")
    return arr


@dataclass(frozen=True)
class Statics:
    """Static quantities at N poses.

    Attributes:
        W: wrench matrices, (N, 6, m) [-, m].
        w_g: gravity wrenches, (N, 6) [N, N m].
        lengths: cable lengths |A_i B_i|, (N, m) [m].
        u: unit vectors from B_i to A_i in the base frame, (N, m, 3) [-].
    """

    W: np.ndarray
    w_g: np.ndarray
    lengths: np.ndarray
    u: np.ndarray


class _Evaluator:
    """A casadi Function evaluated over batches through ``Function.buffer()``.

    Full blocks of ``chunk`` poses go through ``fun.map(chunk)``; the last, partial block
    through a map of the next power of two (so a batch of N poses never computes more
    than about 2 N), and a single pose through ``fun`` itself. Buffers are built once per
    (thread, block size).
    """

    def __init__(
        self, fun: ca.Function, in_sizes: list[int], out_sizes: list[int], chunk: int
    ) -> None:
        self.fun = fun
        self.chunk = chunk
        self.in_sizes = in_sizes
        self.out_sizes = out_sizes
        self._maps: dict[int, ca.Function] = {}
        self._local = threading.local()

    def _state(self, n: int):
        states = getattr(self._local, "states", None)
        if states is None:
            states = self._local.states = {}
        state = states.get(n)
        if state is None:
            fun = self.fun if n == 1 else self._maps.get(n)
            if fun is None:
                fun = self._maps[n] = self.fun.map(n)
            buf, trigger = fun.buffer()
            ins = [np.zeros((n, s)) for s in self.in_sizes]
            outs = [np.zeros((n, s)) for s in self.out_sizes]
            for i, v in enumerate(ins):
                buf.set_arg(i, memoryview(v))
            for i, o in enumerate(outs):
                buf.set_res(i, memoryview(o))
            state = states[n] = (buf, trigger, ins, outs)
        return state

    def one(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate at one point; returns views into internal buffers (copy to keep)."""
        _, trigger, ins, outs = self._state(1)
        for dst, src in zip(ins, args, strict=True):
            dst[0] = src
        trigger()
        return [o[0] for o in outs]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate at N points: each argument is (N, size) (or broadcastable to it)."""
        n = args[0].shape[0]
        results = [np.empty((n, s)) for s in self.out_sizes]
        for start in range(0, n, self.chunk):
            stop = min(start + self.chunk, n)
            k = stop - start
            size = self.chunk if k == self.chunk else 1 << (k - 1).bit_length()
            _, trigger, ins, outs = self._state(size)
            for dst, src in zip(ins, args, strict=True):
                dst[:k] = src[start:stop]
                if k < size:
                    dst[k:] = src[start]  # pad with a valid point
            trigger()
            for r, o in zip(results, outs, strict=True):
                r[start:stop] = o[:k]
        return results


_ZERO6 = np.zeros(6)
_ONE = np.ones(1)
_ZERO1 = np.zeros(1)


def _cache_dir() -> Path:
    root = os.environ.get("CDPR_WS_CACHE")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cdpr_ws"


def _compiler() -> str | None:
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


_CFLAGS = ("-O2", "-fPIC", "-shared")


def _generate_source(funs: list[ca.Function], folder: Path) -> tuple[Path, str]:
    """Write the C source of ``funs`` into ``folder``; return its path and its hash."""
    cname = "cdpr_gen.c"
    cg = ca.CodeGenerator(cname, {"with_header": False})
    for f in funs:
        cg.add(f)
    cg.generate(str(folder) + os.sep)
    src = folder / cname
    h = hashlib.sha256(src.read_bytes())
    h.update(" ".join(_CFLAGS).encode())
    h.update(ca.__version__.encode())
    return src, h.hexdigest()[:20]


def _build_library(
    src: Path, key: str, tag: str, folder: Path, flags: tuple[str, ...] = ()
) -> Path | None:
    """Compile the C file ``src`` into ``folder``/cdpr_<tag>_<key>.so unless it is there
    (written to a temporary name and renamed); None when there is no compiler. Raises
    OSError or SubprocessError when the build fails."""
    prefix = "".join(ch for ch in tag if ch.isalnum() or ch in "-_")[:24]
    lib = folder / f"cdpr_{prefix + '_' if prefix else ''}{key}.so"
    if not lib.exists():
        cc = _compiler()
        if cc is None:
            return None
        with atomic_path(lib) as out:  # removed if the compiler fails
            cmd = [cc, *_CFLAGS, *flags, str(src), "-o", str(out), "-lm"]
            subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    return lib


def compile_c_source(source: str, tag: str = "", flags: tuple[str, ...] = ()) -> Path | None:
    """Compile a hand-written C ``source`` to a shared library, cached on disk as
    :func:`compile_functions` does (under a hash of the source and the flags; ``flags``
    are added after the default ones); returns its path, or None when no compiler is
    found or the build fails."""
    folder = _cache_dir()
    h = hashlib.sha256(source.encode())
    h.update(" ".join((*_CFLAGS, *flags)).encode())
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            src = Path(tmp) / "cdpr_kernel.c"
            src.write_text(source)
            return _build_library(src, h.hexdigest()[:20], tag, folder, flags)
    except (OSError, subprocess.SubprocessError):
        return None


def compile_functions(
    funs: list[ca.Function], tag: str = ""
) -> tuple[list[ca.Function], Path] | None:
    """Generate C for ``funs``, compile it with the system compiler, load it.

    The shared library is cached on disk (``$CDPR_WS_CACHE`` or ``~/.cache/cdpr_ws``)
    under a hash of the generated C source itself (plus the compiler flags and the
    CasADi version), so any change of the functions gives a new library and a stale
    one is never loaded. It is written to a temporary name and renamed
    (:func:`cdpr_ws.io.atomic_path`), so concurrent
    or interrupted builds never leave a broken library. ``tag`` only prefixes the file
    name (e.g. the robot name) for humans. Returns None when no compiler is found or
    compilation fails: callers keep the interpreted functions. Otherwise returns the
    loaded functions and the library's path.
    """
    folder = _cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            src, key = _generate_source(funs, Path(tmp))
            lib = _build_library(src, key, tag, folder)
            if lib is None:
                return None
    except (OSError, subprocess.SubprocessError):
        return None
    try:
        loaded = [ca.external(f.name(), str(lib)) for f in funs]
    except RuntimeError:
        return None
    return loaded, lib


class CodegenWarning(CdprWarning, RuntimeWarning):
    """Generated C code could not be compiled (no C compiler, or the build failed): the
    object that asked for it runs the same CasADi functions interpreted, several times
    slower (a 1 kHz loop may then miss its period). The object records it in its
    ``codegen_used`` flag. Silence it by asking for no code generation
    (``codegen=False``)."""


def compile_or_keep(funs: list[ca.Function], tag: str) -> tuple[list[ca.Function], bool]:
    """``funs`` compiled to C by :func:`compile_functions` (cached on disk), and True; or
    ``funs`` unchanged and False, with a :class:`CodegenWarning`, when they cannot be
    compiled. ``tag`` names the functions in the library's file name and the warning;
    a hash of the functions (code and embedded constants) is appended to it."""
    h = hashlib.sha256()
    for f in funs:
        h.update(f.serialize().encode())
    compiled = compile_functions(funs, f"{tag}-{h.hexdigest()[:8]}")
    if compiled is None:
        warnings.warn(
            f"cdpr_ws: the generated C code of {tag!r} could not be compiled (no C "
            "compiler, or the build failed): running it interpreted, several times slower",
            CodegenWarning,
            stacklevel=4,  # the user's line: Controller(...) or Plant(...)
        )
        return list(funs), False
    return list(compiled[0]), True


PULLEY_SINGULAR = 1e-12
"""Distance [m] of an anchor from its pulley's swivel axis below which the swivel angle
is taken from the pulley's reference direction (:func:`pulley_frames`)."""


def pulley_frames(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Per cable, ``k`` (m, 3), the direction in which the cable runs into its pulley
    (minus the swivel axis), and ``e_ref`` (m, 3), a unit vector normal to ``k``: the
    direction the pulley faces when its anchor lies on the swivel axis (where the swivel
    angle is undefined). ``e_ref`` points from the axis towards the exit points' centroid
    (the frame's middle), or along any normal of ``k`` when the centroid is on the axis.
    Rows of cables without a pulley are computed all the same (unused)."""
    axis = (
        np.tile([0.0, 0.0, -1.0], (robot.m, 1))
        if robot.pulleys is None
        else np.asarray(robot.pulleys.axis, dtype=float)
    )
    k = -axis
    towards = robot.a.mean(axis=0) - robot.a
    e_ref = towards - np.sum(towards * k, axis=1, keepdims=True) * k
    norm = np.linalg.norm(e_ref, axis=1)
    for i in np.nonzero(norm < 1e-9)[0]:
        trial = np.eye(3)[int(np.argmin(np.abs(k[i])))]
        e_ref[i] = trial - float(trial @ k[i]) * k[i]
        norm[i] = np.linalg.norm(e_ref[i])
    return k, e_ref / norm[:, None]


def pulley_geometry(a: Any, k: Any, e_ref: Any, radius: Any, anchor: Any) -> tuple[Any, ...]:
    """One cable over a swivelling pulley (docs/workspace.md#pulleys), symbolically.

    The cable runs from the winch along the swivel axis, meets the pulley at the exit
    point A (``a``), travelling along ``k``; the pulley (``radius`` r) swivels about the
    line (A, k) so that its plane holds the anchor B (``anchor``): its centre is
    M = A + r e_r, with e_r the unit normal of k towards B (``e_ref`` when B is on the
    axis). The cable wraps the angle beta on the pulley and leaves it at the tangent
    point C towards B. Works on CasADi SX or MX expressions (3-vectors and scalars).

    Returns:
        (c, length, u, beta, free): the tangent point C [m], the cable length r beta +
        |C - B| [m], the unit vector u from B towards C [-], the wrap angle beta [rad]
        and the free length |C - B| [m].
    """
    d0 = anchor - a
    along = ca.dot(d0, k)
    perp = d0 - along * k
    h = ca.norm_2(perp)
    ok = h > PULLEY_SINGULAR
    e_r = ca.if_else(ok, perp, e_ref) / ca.if_else(ok, h, 1.0)
    d_r = ca.dot(d0, e_r) - radius  # B - M along e_r
    free = ca.sqrt(ca.fmax(d_r * d_r + along * along - radius * radius, 0.0))
    beta = 0.5 * np.pi + ca.atan2(-along, d_r) + ca.atan2(radius, free)
    cb, sb = ca.cos(beta), ca.sin(beta)
    c = a + radius * ((1.0 - cb) * e_r + sb * k)
    u = -(sb * e_r + cb * k)  # minus the direction of travel from C to B
    return c, radius * beta + free, u, beta, free


def _cable_statics(
    a: Any, b: Any, p: ca.SX, rot: ca.SX, pulleys: tuple | None = None
) -> tuple[ca.SX, list, list]:
    """W (6 x m), the cable lengths and unit vectors u_i of cables from the exit points
    ``a`` (3 x m, base frame) to the anchors ``b`` (3 x m, platform frame) at position
    ``p`` and rotation ``rot``: column i of W is [u_i; (R b_i) x u_i] (docs/conventions.md).
    ``pulleys`` is None (point exit points) or ``(radius (m,), k (3 x m), e_ref (3 x m))``
    (:func:`pulley_frames`): a cable of radius > 0 goes over its swivelling pulley
    (:func:`pulley_geometry`), one of radius 0 leaves from its point as without pulleys;
    with a symbolic radius (SX, the parametric model) every cable takes the pulley
    formula, which at r = 0 is the point model up to rounding.
    Shared by :class:`Model` (numbers) and :class:`ParametricModel` (symbols)."""
    cols_w, lengths, units = [], [], []
    for i in range(a.shape[1]):
        rb = rot @ b[:, i]
        if pulleys is not None and (
            isinstance(pulleys[0], ca.SX) or float(pulleys[0][i]) > 0
        ):  # a numeric radius 0 is no pulley; a symbolic one takes the pulley formula
            radius, k, e_ref = pulleys
            r_i = radius[i] if isinstance(radius, ca.SX) else float(radius[i])
            _, ni, ui, _, _ = pulley_geometry(a[:, i], k[:, i], e_ref[:, i], r_i, p + rb)
        else:
            li = a[:, i] - p - rb
            ni = ca.norm_2(li)
            ui = li / ni
        cols_w.append(ca.vertcat(ui, ca.cross(rb, ui)))
        lengths.append(ni)
        units.append(ui)
    return ca.horzcat(*cols_w), lengths, units


def _pulley_args(robot: Robot) -> tuple | None:
    """The ``pulleys`` argument of :func:`_cable_statics` for ``robot`` (None without)."""
    if robot.pulleys is None:
        return None
    k, e_ref = pulley_frames(robot)
    return (np.asarray(robot.pulleys.radius, dtype=float), ca.DM(k.T), ca.DM(e_ref.T))


def _tda_outputs(w_mat: ca.SX, w_g: ca.SX, w_add: ca.SX, g_on: ca.SX) -> list[ca.SX]:
    """The outputs (W, w, tau_p, N, err) of :meth:`Model._build_tda` as expressions of
    ``w_mat``, ``w_g`` and the inputs ``w_add``, ``g_on`` (shared with
    :class:`ParametricModel`)."""
    m = w_mat.shape[1]
    r = m - 6
    w = g_on * w_g + w_add
    wa = w_mat[:, :6]
    sol = ca.solve(wa, ca.horzcat(w_mat[:, 6:], -w))
    basis = []
    for j in range(r):
        e = ca.vertcat(-sol[:, j], ca.DM.eye(r)[:, j])
        for q in basis:
            e = e - ca.dot(q, e) * q
        basis.append(e / ca.norm_2(e))
    tau0 = ca.vertcat(sol[:, r], ca.DM.zeros(r))
    if r == 0:  # m = 6: the tensions are unique, W^-1 (-w); ker W = {0}
        nb = ca.SX(m, 0)
        tau_p = tau0
        err_n = ca.SX(0.0)
    else:
        nb = ca.horzcat(*basis)  # m x r
        tau_p = tau0 - nb @ (nb.T @ tau0)
        err_n = ca.mmax(ca.fabs(w_mat @ nb))
    err_t = ca.mmax(ca.fabs(w_mat @ tau_p + w)) / (1 + ca.mmax(ca.fabs(w)))
    # tau_p must be orthogonal to ker W; cancellation in tau0 - N N^T tau0 shows here
    err = ca.fmax(err_n, err_t)
    if r > 0:
        err_p = ca.mmax(ca.fabs(nb.T @ tau_p)) / (1 + ca.mmax(ca.fabs(tau_p)))
        err = ca.fmax(err, err_p)
        # a huge W_a^{-1} W_b means W_a is near-singular (or W itself is)
        err = ca.if_else(ca.mmax(ca.fabs(sol[:, :r])) < 1e8, err, np.inf)
    w_flat = ca.reshape(w_mat.T, 6 * m, 1)
    n_flat = ca.reshape(nb.T, m * r, 1)
    return [ca.densify(v) for v in (w_flat, w, tau_p, n_flat, err)]


class Model:
    """Symbolic and compiled statics of one robot.

    Build it with :func:`get_model`, which caches one Model per robot (and codegen flag).

    Args:
        robot: the robot.
        codegen: compile the functions to C with the system compiler, cached on disk by
            robot digest (``$CDPR_WS_CACHE`` or ``~/.cache/cdpr_ws``). Falls back to the
            interpreted functions, with ``self.codegen_used = False``, when no compiler
            is found or compilation fails.
    """

    def __init__(self, robot: Robot, *, codegen: bool = False, chunk: int = CHUNK) -> None:
        self.robot = robot
        m = robot.m
        x = ca.SX.sym("x", 6)
        p = x[0:3]
        rot = _rotation_sym(x[3], x[4], x[5])
        a = ca.DM(robot.a.T)  # 3 x m
        b = ca.DM(robot.b.T)
        w_mat, lengths, units = _cable_statics(a, b, p, rot, _pulley_args(robot))  # 6 x m
        force = ca.DM([0.0, 0.0, -robot.mass * robot.gravity])
        rc = rot @ ca.DM(robot.com)
        w_g = ca.vertcat(force, ca.cross(rc, force))
        # Flattened outputs in row-major (numpy) order of (6, m) and (m, 3).
        w_flat = ca.reshape(w_mat.T, 6 * m, 1)
        u_flat = ca.reshape(ca.horzcat(*units), 3 * m, 1)
        dw = ca.jacobian(w_flat, x)  # (6m) x 6, row = r*m + j
        dw_flat = ca.reshape(dw.T, 6 * m * 6, 1)
        self.x_sym = x
        self.R_sym = rot
        self.W_sym = w_mat
        self.w_g_sym = w_g
        self.lengths_sym = ca.vertcat(*lengths)
        # Outputs are densified: the buffer interface writes nonzeros only, so a
        # structural zero would shift every later entry.
        dense = ca.densify
        self.f_statics = ca.Function(
            "cdpr_statics",
            [x],
            [dense(w_flat), dense(w_g), dense(self.lengths_sym), dense(u_flat)],
            ["x"],
            ["W", "w_g", "lengths", "u"],
        )
        self.f_dW = ca.Function("cdpr_dW", [x], [dense(dw_flat)], ["x"], ["dW_dx"])
        self.f_lengths = ca.Function("cdpr_lengths", [x], [dense(self.lengths_sym)], ["x"], ["l"])
        self.f_tda = self._build_tda(x, w_mat, w_g)
        self.f_tda_sym = self.f_tda  # kept symbolic (SX) for functions built on top of it
        self.codegen_used = False
        self.codegen_path: Path | None = None
        if codegen:
            self._try_codegen()
        self._statics = _Evaluator(self.f_statics, [6], [6 * m, 6, m, 3 * m], chunk)
        self._dW = _Evaluator(self.f_dW, [6], [36 * m], chunk)
        self._lengths = _Evaluator(self.f_lengths, [6], [m], chunk)
        r = m - 6
        self._tda = _Evaluator(self.f_tda, [6, 6, 1], [6 * m, 6, m, m * r, 1], chunk)

    @staticmethod
    def _build_tda(x: ca.SX, w_mat: ca.SX, w_g: ca.SX) -> ca.Function:
        """tau_p = -W^+ w and an orthonormal basis N of ker W, symbolically.

        Inputs: pose x, extra wrench w_add, gravity scale g_on (w = g_on w_g + w_add).
        The basis is [-W_a^{-1} W_b; I] (W = [W_a | W_b], W_a the first 6 columns),
        orthonormalised by Gram-Schmidt; tau_p is the particular solution [W_a^{-1}(-w);
        0] projected orthogonally to ker W. ``err`` is max(|W N|, |W tau_p + w| / (1 +
        |w|), |N^T tau_p| / (1 + |tau_p|)), or inf when |W_a^{-1} W_b| > 1e8: callers
        redo the poses where it is not tiny (W_a near-singular) with a QR.
        """
        w_add = ca.SX.sym("w_add", 6)
        g_on = ca.SX.sym("g_on")
        return ca.Function(
            "cdpr_tda",
            [x, w_add, g_on],
            _tda_outputs(w_mat, w_g, w_add, g_on),
            ["x", "w_add", "g_on"],
            ["W", "w", "tau_p", "N", "err"],
        )

    # ---------------------------------------------------------------- codegen
    def _try_codegen(self) -> None:
        funs = [self.f_statics, self.f_dW, self.f_lengths, self.f_tda]
        compiled = compile_functions(funs, self.robot.name)
        if compiled is None:
            warnings.warn(
                f"cdpr_ws: the generated C code of robot {self.robot.name!r}'s model could "
                "not be compiled (no C compiler, or the build failed): running it "
                "interpreted, several times slower (Model.codegen_used is False)",
                CodegenWarning,
                stacklevel=4,
            )
            return
        (self.f_statics, self.f_dW, self.f_lengths, self.f_tda), self.codegen_path = compiled
        self.codegen_used = True

    # ------------------------------------------------------------- evaluation
    @property
    def m(self) -> int:
        """Number of cables."""
        return self.robot.m

    def statics(self, poses: object) -> Statics:
        """W, w_g, cable lengths and unit vectors at poses (N, 6) or (6,)."""
        x = as_poses(poses)
        m = self.m
        w_flat, w_g, lengths, u_flat = self._statics(x)
        return Statics(
            W=w_flat.reshape(-1, 6, m), w_g=w_g, lengths=lengths, u=u_flat.reshape(-1, m, 3)
        )

    def statics_one(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fast path for one pose (6,) already validated: returns fresh (W (6,m), w_g (6,))."""
        w_flat, w_g, _, _ = self._statics.one(pose)
        return w_flat.reshape(6, self.m).copy(), w_g.copy()

    def tda_one(
        self, pose: np.ndarray, w_ext: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """One pose (6,): (W (6, m), w (6,), tau_p (m,), N (m, r), err); views into buffers.

        ``w_ext`` None means gravity. ``err`` large (> 1e-11) means the fast symbolic
        decomposition is inaccurate at this pose; use :func:`cdpr_ws.lambda_space.decompose`.
        """
        fast = self._fast_tda()
        if fast is not None:
            W, w, tau_p, nb, err = fast(pose[None], None if w_ext is None else w_ext[None])
            return W[0], w[0], tau_p[0], nb[0], float(err[0])
        if w_ext is None:
            outs = self._tda.one(pose, _ZERO6, _ONE)
        else:
            outs = self._tda.one(pose, w_ext, _ZERO1)
        w_flat, w, tau_p, n_flat, err = outs
        m = self.m
        e = float(err[0])
        if not (np.isfinite(tau_p).all() and np.isfinite(n_flat).all()):
            e = np.inf  # (the compiled max ignores NaN: a singular W_a reads err = 0)
        return w_flat.reshape(6, m), w, tau_p, n_flat.reshape(m, m - 6), e

    def _fast_tda(self):
        """The C kernel of :mod:`cdpr_ws.statics_kernel` when this model is compiled
        (``codegen_used``) and its robot has no pulleys and at most 16 cables; else None
        (the CasADi function)."""
        fast = self.__dict__.get("_fast")
        if fast is None:
            ok = (
                self.codegen_used
                and self.robot.pulleys is None
                and 6 <= self.robot.m <= statics_kernel.MAX_CABLES
            )
            fun = statics_kernel.load(compile_c_source) if ok else None
            fast = self._fast = False if fun is None else statics_kernel.Tda(fun, self.robot)
        return fast or None

    def tda(self, poses: object, w_ext: object = None) -> tuple[np.ndarray, ...]:
        """Batched (W (N,6,m), w (N,6), tau_p (N,m), N (N,m,r), err (N,)); see tda_one."""
        x = as_poses(poses)
        w_add = None
        if w_ext is not None:
            w_add = np.ascontiguousarray(
                np.broadcast_to(np.asarray(w_ext, dtype=float), (x.shape[0], 6))
            )
        n = x.shape[0]
        if w_add is None:
            w_add, g_on = np.zeros((n, 6)), np.ones((n, 1))
        else:
            g_on = np.zeros((n, 1))
        fast = self._fast_tda()
        if fast is not None:
            w_b, w, tau_p, nb, err = fast(x, None if w_ext is None else w_add)
        else:
            w_flat, w, tau_p, n_flat, err = self._tda(x, w_add, g_on)
            m = self.m
            w_b = w_flat.reshape(-1, 6, m)
            nb = n_flat.reshape(x.shape[0], m, m - 6)  # (explicit: r = 0 has no -1 size)
            err = err[:, 0]
        # A max ignores NaN, so a singular W_a (NaN tau_p) would read err = 0: such poses
        # are flagged here, for the caller's rank-revealing QR path (both kernels).
        finite = np.isfinite(tau_p).all(axis=1) & np.isfinite(nb).all(axis=(1, 2))
        err = np.where(finite, err, np.inf)
        return (w_b, w, tau_p, nb, err)

    def wrench_matrix(self, poses: object) -> np.ndarray:
        """Wrench matrices W(x), (N, 6, m)."""
        return self.statics(poses).W

    def gravity_wrench(self, poses: object) -> np.ndarray:
        """Gravity wrenches w_g(x), (N, 6) [N, N m]."""
        return self.statics(poses).w_g

    def cable_lengths(self, poses: object) -> np.ndarray:
        """Cable lengths |A_i B_i|, (N, m) [m]."""
        (lengths,) = self._lengths(as_poses(poses))
        return lengths

    def exit_points(self, poses: object) -> tuple[np.ndarray, np.ndarray]:
        """Where each cable's straight, free segment starts, and its length, at poses.

        Returns ``(c, free)``: the points C_i (N, m, 3) [m] where the cables leave their
        pulleys (docs/workspace.md#pulleys), and the free lengths |C_i - B_i| (N, m) [m].
        Without pulleys C_i = A_i and the free length is the cable length.
        """
        x = as_poses(poses)
        m = self.m
        if self.robot.pulleys is None:
            return np.broadcast_to(self.robot.a, (x.shape[0], m, 3)).copy(), self.cable_lengths(x)
        evaluator = self.__dict__.get("_exits")
        if evaluator is None:
            evaluator = self._exits = _Evaluator(
                _exits_function(self.robot), [6], [3 * m, m], CHUNK
            )
        c_flat, free = evaluator(x)
        return c_flat.reshape(-1, m, 3), free

    def wrench_jacobian(self, poses: object) -> np.ndarray:
        """dW/dx, (N, 6, m, 6): entry [k, r, j, c] = d W[r, j] / d x_c at pose k."""
        (dw,) = self._dW(as_poses(poses))
        return dw.reshape(-1, 6, self.m, 6)


def _exits_function(robot: Robot) -> ca.Function:
    """x -> (C_i flattened (3 m), free lengths (m)) of :meth:`Model.exit_points` (SX)."""
    x = ca.SX.sym("x", 6)
    p = x[0:3]
    rot = _rotation_sym(x[3], x[4], x[5])
    radius, k, e_ref = _pulley_args(robot)  # type: ignore[misc]
    points, frees = [], []
    for i in range(robot.m):
        a_i = ca.DM(robot.a[i])
        anchor = p + rot @ ca.DM(robot.b[i])
        if radius[i] > 0:
            c, _, _, _, free = pulley_geometry(a_i, k[:, i], e_ref[:, i], float(radius[i]), anchor)
        else:
            c, free = a_i, ca.norm_2(a_i - anchor)
        points.append(c)
        frees.append(free)
    dense = ca.densify
    return ca.Function(
        "cdpr_exits",
        [x],
        [dense(ca.vertcat(*points)), dense(ca.vertcat(*frees))],
        ["x"],
        ["c", "free"],
    )


_MODELS: OrderedDict[tuple[str, bool], Model] = OrderedDict()
_MODELS_LOCK = threading.Lock()
_MODELS_MAX = 32


def get_model(robot: Robot, *, codegen: bool = False) -> Model:
    """The cached :class:`Model` of ``robot`` (built on first use).

    Models are keyed by the robot's digest (geometry, mass, centre of mass, gravity:
    everything the model depends on), so equal robots share one; at most 32 are kept.
    """
    key = (robot.digest(), codegen)
    with _MODELS_LOCK:
        model = _MODELS.get(key)
        if model is None:
            model = Model(robot, codegen=codegen)
            _MODELS[key] = model
            while len(_MODELS) > _MODELS_MAX:
                _MODELS.popitem(last=False)
        else:
            _MODELS.move_to_end(key)
        return model


# ------------------------------------------------------------ parametric models
PARAM_LAYOUT = ("a", "b", "com", "mass", "gravity")
"""Order of the geometry vector ``q`` of a :class:`ParametricModel`: exit points ``a``
(m x 3, row-major) [m], anchor points ``b`` (m x 3, row-major) [m], centre of mass
``com`` (3,) [m], ``mass`` [kg], ``gravity`` [m/s^2]; 6 m + 5 numbers."""

PULLEY_PARAM_LAYOUT = (*PARAM_LAYOUT, "pulley_radius", "pulley_k", "pulley_e_ref")
"""The geometry vector of a pulley family (``ParametricModel(m, pulleys=True)``):
:data:`PARAM_LAYOUT`, then the radii (m,) [m], and the directions ``k`` and ``e_ref``
of :func:`pulley_frames` (m x 3 each, row-major) [-]; 13 m + 5 numbers."""


def robot_parameters(robot: Robot, *, pulleys: bool = False) -> np.ndarray:
    """The geometry vector ``q`` of ``robot``: (6 m + 5,) in :data:`PARAM_LAYOUT` order,
    or with ``pulleys`` (13 m + 5,) in :data:`PULLEY_PARAM_LAYOUT` order (radii 0 and
    the default axis for a robot without pulleys)."""
    parts = [
        np.asarray(robot.a, dtype=float).reshape(-1),
        np.asarray(robot.b, dtype=float).reshape(-1),
        np.asarray(robot.com, dtype=float).reshape(-1),
        [float(robot.mass), float(robot.gravity)],
    ]
    if pulleys:
        k, e_ref = pulley_frames(robot)
        radius = np.zeros(robot.m) if robot.pulleys is None else robot.pulleys.radius
        parts += [np.asarray(radius, dtype=float), k.reshape(-1), e_ref.reshape(-1)]
    return np.concatenate(parts)


class _BoundEvaluator:
    """An :class:`_Evaluator` whose last input, the geometry vector ``q``, is fixed."""

    def __init__(self, evaluator: _Evaluator, q: np.ndarray) -> None:
        self.evaluator = evaluator
        self.q = np.ascontiguousarray(q, dtype=float)

    def one(self, *args: np.ndarray) -> list[np.ndarray]:
        return self.evaluator.one(*args, self.q)

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        n = args[0].shape[0]
        return self.evaluator(*args, np.broadcast_to(self.q, (n, self.q.size)))


class ParametricModel:
    """The statics of every m-cable robot, with the geometry as an input.

    The CasADi functions of :class:`Model` (``statics``, ``dW``, ``lengths``, ``tda``)
    take one more input, the geometry vector ``q`` of :data:`PARAM_LAYOUT` (exit and
    anchor points, centre of mass, mass, gravity), so one generated and compiled
    function serves a whole family of designs: there is no per-design code generation
    or compilation. :meth:`bind` gives a :class:`Model` of one robot of the family that
    evaluates through it.

    Build it with :func:`get_parametric_model` (one per m, codegen flag and pulley flag
    per process).

    Args:
        m: number of cables.
        codegen: compile the functions to C (cached on disk as for :class:`Model`).
        pulleys: a family of robots with swivelling pulleys: ``q`` follows
            :data:`PULLEY_PARAM_LAYOUT` and every cable takes the pulley formula (radius
            0: the point model up to rounding). Without, :data:`PARAM_LAYOUT`, and only
            robots without pulleys bind.
    """

    def __init__(
        self, m: int, *, codegen: bool = False, chunk: int = CHUNK, pulleys: bool = False
    ) -> None:
        if int(m) < 7:
            raise InputError(f"a parametric model needs m >= 7 cables, got {m}")
        m = int(m)
        self.m = m
        self.pulleys = bool(pulleys)
        x = ca.SX.sym("x", 6)
        nq = (13 if self.pulleys else 6) * m + 5
        q = ca.SX.sym("q", nq)
        p = x[0:3]
        rot = _rotation_sym(x[3], x[4], x[5])
        a = ca.reshape(q[0 : 3 * m], 3, m)  # column i is a_i (q holds a row-major)
        b = ca.reshape(q[3 * m : 6 * m], 3, m)
        com = q[6 * m : 6 * m + 3]
        mass, gravity = q[6 * m + 3], q[6 * m + 4]
        pulley_q = None
        if self.pulleys:
            start = 6 * m + 5
            pulley_q = (
                q[start : start + m],
                ca.reshape(q[start + m : start + 4 * m], 3, m),
                ca.reshape(q[start + 4 * m : start + 7 * m], 3, m),
            )
        w_mat, lengths, units = _cable_statics(a, b, p, rot, pulley_q)
        force = ca.vertcat(0.0, 0.0, -mass * gravity)
        w_g = ca.vertcat(force, ca.cross(rot @ com, force))
        w_flat = ca.reshape(w_mat.T, 6 * m, 1)
        u_flat = ca.reshape(ca.horzcat(*units), 3 * m, 1)
        dw_flat = ca.reshape(ca.jacobian(w_flat, x).T, 6 * m * 6, 1)
        lengths_sym = ca.vertcat(*lengths)
        dense = ca.densify
        w_add = ca.SX.sym("w_add", 6)
        g_on = ca.SX.sym("g_on")
        self.f_statics = ca.Function(
            "cdpr_p_statics",
            [x, q],
            [dense(w_flat), dense(w_g), dense(lengths_sym), dense(u_flat)],
            ["x", "q"],
            ["W", "w_g", "lengths", "u"],
        )
        self.f_dW = ca.Function("cdpr_p_dW", [x, q], [dense(dw_flat)], ["x", "q"], ["dW_dx"])
        self.f_lengths = ca.Function(
            "cdpr_p_lengths", [x, q], [dense(lengths_sym)], ["x", "q"], ["l"]
        )
        self.f_tda = ca.Function(
            "cdpr_p_tda",
            [x, w_add, g_on, q],
            _tda_outputs(w_mat, w_g, w_add, g_on),
            ["x", "w_add", "g_on", "q"],
            ["W", "w", "tau_p", "N", "err"],
        )
        self.codegen_used = False
        self.codegen_path: Path | None = None
        if codegen:
            funs = [self.f_statics, self.f_dW, self.f_lengths, self.f_tda]
            compiled = compile_functions(funs, f"param{m}{'p' if self.pulleys else ''}")
            if compiled is None:
                warnings.warn(
                    f"cdpr_ws: the generated C code of the {m}-cable parametric model could "
                    "not be compiled (no C compiler, or the build failed): running it "
                    "interpreted, several times slower (codegen_used is False)",
                    CodegenWarning,
                    stacklevel=3,
                )
            else:
                (self.f_statics, self.f_dW, self.f_lengths, self.f_tda), self.codegen_path = (
                    compiled
                )
                self.codegen_used = True
        r = m - 6
        self._statics = _Evaluator(self.f_statics, [6, nq], [6 * m, 6, m, 3 * m], chunk)
        self._dW = _Evaluator(self.f_dW, [6, nq], [36 * m], chunk)
        self._lengths = _Evaluator(self.f_lengths, [6, nq], [m], chunk)
        self._tda = _Evaluator(self.f_tda, [6, 6, 1, nq], [6 * m, 6, m, m * r, 1], chunk)

    def bind(self, robot: Robot) -> Model:
        """A :class:`Model` of ``robot`` (m cables) that evaluates through this family's
        functions with ``q = robot_parameters(robot)``. It has every evaluation method
        of a Model (``statics``, ``tda``, ``cable_lengths``, ...), not the symbolic
        attributes (``x_sym``, ``f_tda_sym``)."""
        if robot.m != self.m:
            raise InputError(
                f"robot {robot.name} has {robot.m} cables; this parametric model has {self.m}"
            )
        if (robot.pulleys is not None) != self.pulleys:
            raise InputError(
                f"robot {robot.name} has pulleys: bind it to a pulley family "
                "(get_parametric_model(m, pulleys=True))"
                if robot.pulleys is not None
                else f"robot {robot.name} has no pulleys: bind it to a family without"
            )
        return _BoundModel(self, robot)


class _BoundModel(Model):
    """A :class:`Model` of one robot evaluated through a :class:`ParametricModel`."""

    def __init__(self, family: ParametricModel, robot: Robot) -> None:  # no super(): no build
        q = robot_parameters(robot, pulleys=family.pulleys)
        self.robot = robot
        self.family = family
        self.codegen_used = family.codegen_used
        self.codegen_path = family.codegen_path
        self._statics = _BoundEvaluator(family._statics, q)  # type: ignore[assignment]
        self._dW = _BoundEvaluator(family._dW, q)  # type: ignore[assignment]
        self._lengths = _BoundEvaluator(family._lengths, q)  # type: ignore[assignment]
        self._tda = _BoundEvaluator(family._tda, q)  # type: ignore[assignment]


_FAMILIES: dict[tuple[int, bool, bool], ParametricModel] = {}


def get_parametric_model(m: int, *, codegen: bool = True, pulleys: bool = False) -> ParametricModel:
    """The process's :class:`ParametricModel` of m-cable robots, with or without pulleys
    (built on first use)."""
    key = (int(m), bool(codegen), bool(pulleys))
    with _MODELS_LOCK:
        family = _FAMILIES.get(key)
        if family is None:
            family = _FAMILIES[key] = ParametricModel(m, codegen=codegen, pulleys=pulleys)
        return family


def use_parametric_model(robot: Robot, *, codegen: bool = True) -> Model:
    """Make :func:`get_model` of ``robot`` return the model bound from the m-cable
    :class:`ParametricModel` (compiled once per process and family), and return it.

    Every analysis that goes through ``get_model`` (``compute_workspace``,
    ``classify_poses``, ...) then evaluates ``robot`` with no code generation of its own.
    """
    family = get_parametric_model(robot.m, codegen=codegen, pulleys=robot.pulleys is not None)
    model = family.bind(robot)
    key = (robot.digest(), codegen)
    with _MODELS_LOCK:
        _MODELS[key] = model
        _MODELS.move_to_end(key)
        while len(_MODELS) > _MODELS_MAX:
            _MODELS.popitem(last=False)
    return model
