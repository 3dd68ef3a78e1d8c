"""Load and install the native polytropic air-spring callback (``_airspring.c``).

MuJoCo calls ``mjcb_act_bias`` for every actuator with ``biastype="user"``. busuq installs a C
function (through ctypes) rather than a Python one: it is about twice as fast, and it is the
only kind ``mujoco.rollout`` and ``mujoco.batch.Batch`` accept. The callback is process-wide;
it reads all its constants from the model (``actuator_biasprm``), so any number of bus models
with different masses share it. Actuators of other models without busuq's tag get zero force.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import threading
from typing import Any

import mujoco
import numpy as np

_BIAS_FN = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int)
_TIME_FN = ctypes.CFUNCTYPE(ctypes.c_double)


@functools.cache
def _library() -> ctypes.CDLL:
    try:
        module = importlib.import_module("busuq.envs._airspring")
    except ImportError as exc:  # pragma: no cover - build problem
        raise ImportError(
            "busuq's native air-spring callback is not built; reinstall busuq "
            "(`pip install --no-build-isolation -e .` in the repository)"
        ) from exc
    lib = ctypes.CDLL(module.__file__)
    lib.busuq_mujoco_header_version.restype = ctypes.c_int
    compiled = lib.busuq_mujoco_header_version()
    running = mujoco.mj_version()
    if compiled != running:
        raise ImportError(
            f"busuq's air-spring callback was compiled against MuJoCo {compiled} but MuJoCo "
            f"{running} is running; reinstall busuq against this MuJoCo"
        )
    return lib


@functools.cache
def bias_callback() -> ctypes._CFuncPtr:
    """The C function ``busuq_airspring_bias`` as a ctypes function pointer."""
    lib = _library()
    return ctypes.cast(lib.busuq_airspring_bias, _BIAS_FN)


@functools.cache
def dyn_callback() -> ctypes._CFuncPtr:
    """The C function ``busuq_reservoir_dyn`` (reservoir dynamics) as a function pointer."""
    return ctypes.cast(_library().busuq_reservoir_dyn, _BIAS_FN)


def _install_one(fn: ctypes._CFuncPtr, get: Any, set_: Any, name: str) -> None:
    current = get()
    if current is None or current is fn:
        if current is None:
            set_(fn)
        return
    addr = ctypes.cast(fn, ctypes.c_void_p).value
    try:
        cur_addr = ctypes.cast(current, ctypes.c_void_p).value
    except (TypeError, ctypes.ArgumentError):
        cur_addr = None
    if cur_addr != addr:
        raise RuntimeError(
            f"another {name} callback is installed; busuq's air springs need their own "
            f"(call mujoco.set_{name}(None) first)"
        )


def install(*, reservoir: bool = False) -> None:
    """Install the spring callback as ``mjcb_act_bias`` (idempotent), and with
    ``reservoir`` the reservoir dynamics as ``mjcb_act_dyn``.

    Raises:
        RuntimeError: another (non-busuq) callback is already installed there.
    """
    _install_one(bias_callback(), mujoco.get_mjcb_act_bias, mujoco.set_mjcb_act_bias,
                 "mjcb_act_bias")
    if reservoir:
        _install_one(dyn_callback(), mujoco.get_mjcb_act_dyn, mujoco.set_mjcb_act_dyn,
                     "mjcb_act_dyn")


# --------------------------------------------------------------------------- profiling timers
@functools.cache
def no_time_callback() -> ctypes._CFuncPtr:
    """The C function ``busuq_no_time`` (a clock that reads 0) as a ctypes function pointer."""
    return ctypes.cast(_library().busuq_no_time, _TIME_FN)


class _TimersOff:
    """Context manager: MuJoCo's profiling timers off (``mjcb_time`` reads 0) inside it.

    MuJoCo fills ``MjData.timer`` by reading ``mjcb_time`` about 30 times per ``mj_step``;
    MuJoCo's Python bindings install a real clock there, and for the 7-DOF bus those reads
    cost about a fifth of a step. Inside this context ``mjcb_time`` is busuq's C clock that
    always reads 0; on leaving, the previous callback (the bindings' clock or the user's) is
    restored. No simulated number depends on it; only ``MjData.timer`` durations read 0 for
    the steps taken inside (their counts still advance). Re-entrant and thread-safe: the
    callback is process-wide, so it is swapped when the first user enters and restored
    when the last one leaves.
    """

    __slots__ = ()
    _lock = threading.Lock()
    _depth = 0
    _saved: Any = None

    def __enter__(self) -> None:
        cls = type(self)
        with cls._lock:
            if cls._depth == 0:
                cls._saved = mujoco.get_mjcb_time()
                mujoco.set_mjcb_time(no_time_callback())
            cls._depth += 1

    def __exit__(self, *exc: object) -> None:
        cls = type(self)
        with cls._lock:
            cls._depth -= 1
            if cls._depth == 0:
                mujoco.set_mjcb_time(cls._saved)
                cls._saved = None


#: The shared :class:`_TimersOff` context (``with timers_off: mujoco.mj_step(...)``).
timers_off = _TimersOff()


# --------------------------------------------------------------------------- episode core
_I64 = ctypes.c_int64
_P = ctypes.c_void_p


class _CoreStruct(ctypes.Structure):
    """Mirror of ``busuq_core`` in ``_episode.c`` (field order and types must match)."""

    _fields_ = [(name, _I64) for name in (
        "n", "ns", "ny", "obs_dim", "nz", "horizon", "semi",
        "s_qp", "s_qv", "s_qvp", "s_rd", "s_wk",
        "y_z", "y_quad", "y_check", "y_wk",
        "damper0", "active0", "tyre0")] + [
        ("m_ptr", _P), ("m_row", _P), ("m_val", _P)] + [
        (name, ctypes.c_double) for name in (
            "c0", "c1", "fmax", "inv_dt", "energy_w", "penalty")] + [
        (name, _P) for name in (
            "S", "Y", "quad_scale", "W", "check_thr", "terms", "reward", "road", "k",
            "obs_lo", "obs_hi")]


def address(array: Any) -> int:
    """Address of a NumPy array's first element (the caller knows its layout)."""
    return array.__array_interface__["data"][0]


def _address(array: Any, dtype: Any) -> int:
    """Address of a C-contiguous array of ``dtype`` (checked: C reads it without copying)."""
    if not isinstance(array, np.ndarray) or array.dtype != np.dtype(dtype) \
            or not array.flags.c_contiguous:
        raise TypeError(f"native episode core needs a C-contiguous {np.dtype(dtype)} array, "
                        f"got {type(array).__name__} "
                        f"{getattr(array, 'dtype', None)}")
    return int(address(array))


class NativeCore:
    """The native per-step arithmetic of an :class:`~busuq.envs.bus_env.EpisodeCore`.

    Holds a ``busuq_core`` struct pointing at the core's own NumPy arrays (which the core
    never reallocates) and the two C functions. :meth:`controls` and :meth:`observe` do what
    the core's documented NumPy expressions do, in one C call each.

    Args:
        core: the episode core; its arrays must stay the same objects for its lifetime.
    """

    def __init__(self, core: Any) -> None:
        lib = _library()
        f_ctrl = lib.busuq_core_controls
        f_ctrl.restype = _I64
        f_ctrl.argtypes = [_P, _P, _P, _I64, _P, _I64, _P]
        f_obs = lib.busuq_core_observe
        f_obs.restype = _I64
        f_obs.argtypes = [_P, _P, _I64, _P, _I64, _P, _P, _P, _P, _P]
        f_chk = lib.busuq_check_actions
        f_chk.restype = _I64
        f_chk.argtypes = [_P, _I64]
        self._f_ctrl, self._f_obs, self._f_chk = f_ctrl, f_obs, f_chk
        f64 = np.float64
        M = np.asarray(core.M, f64)
        # M by columns without its zeros
        cols = [np.flatnonzero(M[:, j]) for j in range(M.shape[1])]
        self.m_ptr = np.concatenate([[0], np.cumsum([c.size for c in cols])]).astype(np.int64)
        self.m_row = np.concatenate(cols).astype(np.int64)
        self.m_val = np.concatenate([M[c, j] for j, c in enumerate(cols)]).astype(f64)
        self.obs_lo = np.ascontiguousarray(core.obs_lo32, f64)
        self.obs_hi = np.ascontiguousarray(core.obs_hi32, f64)
        self.W = np.ascontiguousarray(core.W, f64)
        sc, yc = core.s_cols, core.y_cols

        def start(sl: Any) -> int:
            return int(sl.start) if isinstance(sl, slice) else int(sl)

        nu = int(core.bus.model.nu)

        def first4(sl: Any) -> int:
            idx = np.arange(nu)[sl] if isinstance(sl, slice) else np.asarray(sl)
            if idx.size != 4 or not np.array_equal(idx, idx[0] + np.arange(4)):
                raise ValueError("native episode core needs 4 consecutive controls per kind")
            return int(idx[0])

        st = _CoreStruct()
        st.n, st.ns, st.ny = core.n, core.ns, core.Y.shape[1]
        st.obs_dim, st.nz, st.horizon = core.obs_dim, core.S[:, sc["wk"]].shape[1], core.horizon
        st.semi = int(core.semi)
        st.s_qp, st.s_qv, st.s_qvp = start(sc["qpos"]), start(sc["qvel"]), start(sc["qvel_prev"])
        st.s_rd, st.s_wk = start(sc["road"]), start(sc["wk"])
        st.y_z, st.y_quad, st.y_check, st.y_wk = (start(yc["z"]), start(yc["quad"]),
                                                  start(yc["check"]), start(yc["wk"]))
        st.damper0, st.active0 = first4(core.damper_sl), first4(core.active_sl)
        st.tyre0 = first4(core.tyre_sl)
        st.m_ptr = _address(self.m_ptr, np.int64)
        st.m_row = _address(self.m_row, np.int64)
        st.m_val = _address(self.m_val, f64)
        st.c0, st.c1, st.fmax = core.c0, core.c1, core.s.max_active_force_n
        st.inv_dt, st.energy_w, st.penalty = core.inv_dt, core._energy, core._penalty
        for name in ("S", "Y", "quad_scale", "check_thr", "terms", "reward", "road"):
            setattr(st, name, _address(getattr(core, name), f64))
        st.W = _address(self.W, f64)
        st.k = _address(core.k, np.int64)
        st.obs_lo, st.obs_hi = _address(self.obs_lo, f64), _address(self.obs_hi, f64)
        self.struct = st
        self._ptr = ctypes.addressof(st)
        self._core = core  # keeps the arrays alive as long as the struct

    def check_actions(self, a_ptr: int, count: int) -> int:
        """``busuq_check_actions``: 0, or 1 + the index of the first NaN / |a| > 1 entry."""
        return self._f_chk(a_ptr, count)

    def controls(self, a_ptr: int, ctrl_ptr: int, ctrl_stride: int, rows_ptr: int | None,
                 m: int, q1_ptr: int) -> int:
        """``busuq_core_controls``; returns 0 or 1 + the index of the first bad action."""
        return self._f_ctrl(self._ptr, a_ptr, ctrl_ptr, ctrl_stride, rows_ptr, m, q1_ptr)

    def observe(self, qpos_ptr: int, qpos_stride: int, qvel_ptr: int, qvel_stride: int,
                road_ptr: int, a_ptr: int | None, obs_ptr: int, term_ptr: int,
                trunc_ptr: int) -> int:
        """``busuq_core_observe``; returns the number of rows with a non-finite state."""
        return self._f_obs(self._ptr, qpos_ptr, qpos_stride, qvel_ptr, qvel_stride, road_ptr,
                           a_ptr, obs_ptr, term_ptr, trunc_ptr)
