"""A native CPU kernel for the simulator's explicit Runge-Kutta step (XLA FFI).

On this project's 2-core CPU, XLA splits one Dopri8 step of the tether into
about 190 small kernels: 310 us per step at n = 1000, of which the 13
vector-field evaluations take 185 us and the stage sums most of the rest
(docs/simulation.md). ``_native/rk_step.cc`` writes the same step by hand in
C++: the stage combinations of the tableau and the displacement-form vector
field of :func:`tether_jax.physics.dynamics.displacement_accelerations`, on the
simulator's flat component-major state, with its J2 term and its tides (the
tides' body positions are computed here in JAX, once per step for all stage
times, and the kernel adds their tidal acceleration and power per node). It is an XLA FFI handler, so it runs
inside the jit-compiled :func:`diffrax.diffeqsolve` loop, and diffrax keeps
the step control, saving, events and the interpolation.

Build: the first use compiles the source with the system C++ compiler
(``$CXX``, else ``c++``/``g++``) into a cache directory (``$TETHER_JAX_CACHE``,
else ``~/.cache/tether_jax``), keyed by the source, the flags, jaxlib's FFI
headers and this CPU; later processes load it. The SHA-256 of the built
library is stored beside it (``.so.sha256``) and checked before every load: a
truncated, emptied or altered library (which ``ctypes`` would map and crash on,
SIGBUS) is rebuilt instead of loaded. No compiler, or a failed
build: :func:`available` is False, :func:`unavailable_reason` says why, and the
simulator uses the pure-JAX solvers (same results to round-off). Set
``TETHER_JAX_NATIVE=0`` to switch the kernel off.

Differentiation: the kernel has a custom JVP whose tangent is the pure-JAX
step's (so forward and reverse mode see exactly the pure-JAX derivative);
``vmap`` runs the kernel once per batch element.

Flags: ``-O3 -march=native -fno-math-errno``: IEEE arithmetic (no fast-math);
``-fno-math-errno`` only stops ``sqrt`` from setting ``errno``, which lets it
vectorise. The sums may be taken in another order than XLA's, so results
agree with the pure-JAX solvers to round-off, not bit for bit (tested).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.solvers import UnrolledERK, result_if_finite, rk_stages, solver_class
from ..physics.climber import FRICTION_TIME

__all__ = ["available", "native_climb_solver", "native_solver", "unavailable_reason"]

SOURCE = Path(__file__).with_name("_native") / "rk_step.cc"
TARGET = "tether_jax_rk_step"
CLIMB_TARGET = "tether_jax_climb_step"
FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-std=c++17", "-shared", "-fPIC")

_lock = threading.Lock()
_state: dict = {"checked": False, "ok": False, "reason": None, "lib": None}


def _cache_dir() -> Path:
    from .._base.cache import cache_root

    return cache_root()


def _cpu_signature() -> str:
    """This CPU's model and feature flags (``-march=native`` code is only valid on them)."""
    text = platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("model name", "flags", "Features")):
                    text += line
                if line.strip() == "":
                    break
    except OSError:
        text += platform.processor()
    return text


def _compiler() -> str | None:
    for name in (os.environ.get("CXX"), "c++", "g++", "clang++"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _digest_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def verified(path: Path) -> bool:
    """Whether the cached library at ``path`` matches the SHA-256 recorded when it was built."""
    try:
        expected = _digest_path(path).read_text().strip()
        return len(expected) == 64 and _sha256(path) == expected
    except OSError:
        return False


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _build() -> Path:
    """Compile the kernel (once per source, flags, headers and CPU) and return the library's path.

    A cached library is used only if its SHA-256 matches the one written when
    it was built; otherwise (truncated, garbage, missing digest) it is rebuilt.
    """
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler found ($CXX, c++, g++, clang++)")
    include = jax.ffi.include_dir()
    key = hashlib.sha256()
    key.update(SOURCE.read_bytes())
    key.update(" ".join(FLAGS).encode())
    key.update(cxx.encode())
    key.update((Path(include) / "xla" / "ffi" / "api" / "ffi.h").read_bytes())
    key.update(_cpu_signature().encode())
    cache = _cache_dir()
    path = cache / f"tether_rk_step-{key.hexdigest()[:16]}.so"
    if path.exists() and verified(path):
        return path
    cache.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=cache, suffix=".so.tmp")
    os.close(fd)
    try:
        cmd = [cxx, *FLAGS, "-isystem", include, str(SOURCE), "-o", tmp]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE.name} failed ({' '.join(cmd)}):\n{done.stderr[-2000:]}")
        digest = _sha256(Path(tmp))
        # The digest first, then the library, each atomically: a concurrent
        # process sees a library whose digest matches, or rebuilds.
        _write_atomic(_digest_path(path), digest.encode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    if not verified(path):
        raise RuntimeError(f"the built library {path} does not match its SHA-256 (changed while building?)")
    return path


def _load() -> None:
    if os.environ.get("TETHER_JAX_NATIVE", "1").lower() in ("0", "false", "off", "no"):
        raise RuntimeError("switched off by TETHER_JAX_NATIVE")
    if jax.default_backend() != "cpu":
        raise RuntimeError(f"the kernel is for the CPU backend, not {jax.default_backend()!r}")
    path = _build()
    lib = ctypes.cdll.LoadLibrary(str(path))
    jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(lib.TetherRkStep), platform="cpu")
    jax.ffi.register_ffi_target(CLIMB_TARGET, jax.ffi.pycapsule(lib.TetherClimbStep), platform="cpu")
    _state["lib"] = lib  # kept alive: the registered handler points into it


def available() -> bool:
    """Whether the native step can be used (builds and registers it on the first call)."""
    with _lock:
        if not _state["checked"]:
            try:
                _load()
                _state["ok"] = True
            except Exception as err:  # noqa: BLE001 - any failure means: use the pure-JAX path
                _state["ok"], _state["reason"] = False, f"{type(err).__name__}: {err}"
            _state["checked"] = True
    return _state["ok"]


def unavailable_reason() -> str | None:
    """Why :func:`available` is False (None when it is True or was not asked yet)."""
    return _state["reason"]


# ---------------------------------------------------------------- the step
def _tableau_arrays(tab: diffrax.ButcherTableau):
    s = len(tab.c) + 1
    a = np.zeros((s, s))
    for i, row in enumerate(tab.a_lower):
        a[i + 1, : len(row)] = row
    return a, np.asarray(tab.b_sol, np.float64), np.asarray(tab.b_error, np.float64)


def _bodies(tab: diffrax.ButcherTableau, system, t0, h):
    """(bodies (s x B x 3, flat), mu (B), B): the tidal bodies at every stage time t0 + c_i h.

    One vectorised ephemeris evaluation per step (not one per stage, as the
    pure-JAX field makes); zeros and B = 0 without tides.
    """
    s = len(tab.c) + 1
    if system.tides is None:
        return jnp.zeros(3 * s, jnp.float64), jnp.zeros(1, jnp.float64), 0
    times = t0 + jnp.asarray(np.concatenate([[0.0], np.asarray(tab.c, np.float64)])) * h
    positions = jax.vmap(lambda t: jnp.stack([r for _, r in system.tides.body_positions(t, system.earth)]))(
        times
    )
    mu = jnp.stack([m for m, _ in system.tides.body_positions(t0, system.earth)])
    return jnp.ravel(positions).astype(jnp.float64), mu.astype(jnp.float64), int(mu.shape[0])


#: the tether inputs of both kernels, in their C++ argument order (rk_step.cc:
#: rref, dref, stiffness, rest, damping, inv_masses, mu, omega, j2, radius),
#: named by the fields of tether_jax.native.contract's table they come from
TETHER_INPUTS = (
    "reference.positions",
    "reference.differences",
    "system.stiffness",
    "system.rest_lengths",
    "system.damping",
    "system.masses",
    "system.earth.mu",
    "system.earth.omega",
    "system.earth.j2",
    "system.earth.radius",
)


def tether_inputs(system, reference_cm) -> dict:
    """The tether's kernel inputs by field name (a component-major reference)."""
    f64 = jnp.float64
    earth = system.earth
    return {
        "reference.positions": jnp.ravel(reference_cm.positions),
        "reference.differences": jnp.ravel(reference_cm.differences),
        "system.stiffness": system.stiffness,
        "system.rest_lengths": system.rest_lengths,
        "system.damping": system.damping,
        "system.masses": 1.0 / system.masses,  # the kernel takes the inverse masses
        "system.earth.mu": jnp.asarray(earth.mu, f64),
        "system.earth.omega": jnp.asarray(earth.omega, f64),
        "system.earth.j2": jnp.asarray(0.0 if earth.j2 is None else earth.j2, f64),
        "system.earth.radius": jnp.asarray(earth.radius, f64),
    }


def _ordered(inputs: dict, names) -> list:
    return [inputs[name] for name in names]


def _step_outputs(y0, stages: int):
    """The kernels' outputs: y1, y_err, the stages (s, M), f at y1, and the finite flag."""
    f64 = jnp.float64
    vec = jax.ShapeDtypeStruct(y0.shape, f64)
    return vec, vec, jax.ShapeDtypeStruct((stages, y0.shape[0]), f64), vec, jax.ShapeDtypeStruct((), f64)


def _stages_native(tab, t0, y0, f0, h, have_f0, args):
    a, b_sol, b_err = _tableau_arrays(tab)
    bodies, mu_bodies, n_bodies = _bodies(tab, args.system, t0, h)
    s = a.shape[0]
    f64 = jnp.float64
    call = jax.ffi.ffi_call(TARGET, _step_outputs(y0, s), vmap_method="sequential")
    return call(
        y0,
        f0,
        jnp.asarray(h, f64),
        jnp.asarray(have_f0, f64),
        *_ordered(tether_inputs(args.system, args.reference_cm), TETHER_INPUTS),
        bodies,
        mu_bodies,
        jnp.asarray(a),
        jnp.asarray(b_sol),
        jnp.asarray(b_err),
        ssal=np.int64(1 if tab.ssal else 0),
        n_bodies=np.int64(n_bodies),
    )


#: the climbers' rows of the climb kernel's (9 x K) table, in rk_step.cc's order
CLIMBER_ROWS = (
    "climbers.mass",
    "climbers.direction",
    "climbers.profile.start_time",
    "climbers.profile.accel_time",
    "climbers.profile.cruise_time",
    "climbers.profile.decel_time",
    "climbers.profile.cruise_speed",
    "climbers.gains.kp",
    "climbers.gains.ki",
)
#: the coupling vector's entries (r_min, reaction, feed_forward, tau)
COUPLING_ROWS = ("coupling.r_min", "coupling.reaction", "coupling.feed_forward", "friction_time")


def climb_inputs(args) -> dict:
    """The climb kernel's inputs after the tether's, by field name (``args`` a component-major ClimbArgs)."""
    climbers, coupling, prof = args.climbers, args.coupling, args.climbers.profile
    return {
        "climbers.mass": climbers.mass,
        "climbers.direction": climbers.direction,
        # accel_time, cruise_time: derived from distance and accel_distance, in JAX
        "climbers.profile.start_time": prof.start_time,
        "climbers.profile.accel_time": prof.accel_time,
        "climbers.profile.cruise_time": prof.cruise_time,
        "climbers.profile.decel_time": prof.decel_time,
        "climbers.profile.cruise_speed": prof.cruise_speed,
        "climbers.gains.kp": climbers.gains.kp,
        "climbers.gains.ki": climbers.gains.ki,
        "coupling.r_min": coupling.r_min,
        "coupling.reaction": coupling.reaction,
        "coupling.feed_forward": coupling.feed_forward,
        "friction_time": FRICTION_TIME,
        "geometry.tangents": jnp.ravel(args.geometry.tangents),
        "system.anchor": jnp.asarray(args.system.anchor, jnp.float64),
    }


def _climb_arrays(args):
    """The climb kernel's arguments after the tether's: the climbers (9 x K), the coupling, tangents, anchor."""
    f64 = jnp.float64
    named = climb_inputs(args)
    table = jnp.stack([jnp.atleast_1d(jnp.asarray(r, f64)) for r in _ordered(named, CLIMBER_ROWS)])
    couple = jnp.stack([jnp.asarray(x, f64) for x in _ordered(named, COUPLING_ROWS)])
    return table.ravel(), couple, named["geometry.tangents"], named["system.anchor"]


def _stages_native_climb(tab, t0, y0, f0, h, have_f0, args):
    """The climb's step by the kernel: ``args`` a component-major ClimbArgs."""
    a, b_sol, b_err = _tableau_arrays(tab)
    s = a.shape[0]
    f64 = jnp.float64
    times = t0 + jnp.asarray(np.concatenate([[0.0], np.asarray(tab.c, np.float64)])) * h
    call = jax.ffi.ffi_call(CLIMB_TARGET, _step_outputs(y0, s), vmap_method="sequential")
    return call(
        y0,
        f0,
        jnp.asarray(h, f64),
        jnp.asarray(have_f0, f64),
        *_ordered(tether_inputs(args.system, args.reference), TETHER_INPUTS),
        times.astype(f64),
        *_climb_arrays(args),
        jnp.asarray(a),
        jnp.asarray(b_sol),
        jnp.asarray(b_err),
        ssal=np.int64(1 if tab.ssal else 0),
        friction=np.int64(1 if args.coupling.parking == "friction" else 0),
    )


def _stages_jax(tab, vf, t0, y0, f0, h, have_f0, args):
    """The same outputs as the kernel, from the pure-JAX step (its derivative path)."""
    first = jax.lax.cond(have_f0 != 0, lambda: f0, lambda: vf(t0, y0, args))
    y1, y_err, ks, f_last = rk_stages(tab, vf, t0, y0, first, h, args)
    finite = jnp.isfinite(jnp.dot(y1, jnp.zeros_like(y1))).astype(y1.dtype)
    return y1, y_err, jnp.stack(ks), f_last, finite


def _stages(tab, terms, t0, y0, f0, h, have_f0, args, native=_stages_native):
    """The kernel's step (``native``), with the pure-JAX step's derivative (a custom JVP).

    Every traced value is an argument (a custom JVP may not close over tracers):
    the arrays of ``terms`` too, which diffrax may wrap around traced values.
    """
    dynamic, static = eqx.partition((terms, args), eqx.is_array)

    @jax.custom_jvp
    def stages(t0, y0, f0, h, have_f0, dynamic):
        _, args = eqx.combine(dynamic, static)
        return native(tab, t0, y0, f0, h, have_f0, args)

    @stages.defjvp
    def stages_jvp(primals, tangents):
        def pure(t0, y0, f0, h, have_f0, dynamic):
            terms, args = eqx.combine(dynamic, static)
            return _stages_jax(tab, terms.vf, t0, y0, f0, h, have_f0, args)

        return jax.jvp(pure, primals, tangents)

    return stages(t0, y0, f0, h, have_f0, dynamic)


class _NativeERK(UnrolledERK):
    """An explicit RK solver whose step is the native kernel (the free tether's state)."""

    native_step: ClassVar = staticmethod(_stages_native)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        tab = self.tableau
        h = t1 - t0
        if tab.fsal:
            first_step, f0 = solver_state
            have_f0 = jnp.logical_not(first_step | made_jump)
        else:
            f0, have_f0 = jnp.zeros_like(y0), jnp.array(False)
        y1, y_err, ks, f_last, finite = _stages(tab, terms, t0, y0, f0, h, have_f0, args, self.native_step)
        # The kernel returns the stages stacked, as diffrax's own interpolations
        # take them (slicing them into a tuple would copy every stage, every step).
        dense_info = dict(y0=y0, y1=y1, k=ks)
        new_state = (jnp.array(False), f_last) if tab.fsal else None
        # As solvers.finite_result: an accepted non-finite state ends the solve.
        return y1, y_err, dense_info, new_state, result_if_finite(finite > 0)


class _NativeClimbERK(_NativeERK):
    """An explicit RK solver whose step is the native climb kernel (tether and climbers, no tides)."""

    native_step: ClassVar = staticmethod(_stages_native_climb)


def native_climb_solver(solver_cls: type[diffrax.AbstractERK]) -> type[diffrax.AbstractERK]:
    """The climb-kernel version of an explicit diffrax RK class (same tableau, order, interpolation)."""
    return solver_class(
        _NativeClimbERK,
        solver_cls,
        solver_cls.interpolation_cls,
        f"NativeClimb{solver_cls.__name__}",
        f"{solver_cls.__name__} stepped by the native climb kernel (see :mod:`tether_jax.native.kernel`).",
    )


def native_solver(
    solver_cls: type[diffrax.AbstractERK], name: str | None = None
) -> type[diffrax.AbstractERK]:
    """The native-kernel version of an explicit diffrax RK class (same tableau, order, interpolation).

    The kernel returns the stages stacked, which is how diffrax's own
    interpolations take them, so ``solver_cls``'s interpolation is used as is.
    """
    return solver_class(
        _NativeERK,
        solver_cls,
        solver_cls.interpolation_cls,
        name or f"Native{solver_cls.__name__}",
        f"{solver_cls.__name__} stepped by the native kernel (see :mod:`tether_jax.native.kernel`).",
    )
