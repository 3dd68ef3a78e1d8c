"""ctypes binding of ``_episode.c``: the env's per-step arithmetic in native code.

:class:`NativeCore` holds a ``busuq_core`` struct that points at an
:class:`~busuq.envs.episode.EpisodeCore`'s own NumPy arrays and calls the two C functions
that do, for every row, what the core's documented NumPy expressions do.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from busuq.envs.native import library

_I64 = ctypes.c_int64
_P = ctypes.c_void_p


class _CoreStruct(ctypes.Structure):
    """Mirror of ``busuq_core`` in ``_episode.c`` (field order and types must match)."""

    _fields_ = [(name, _I64) for name in (
        "n", "ns", "ny", "obs_dim", "nflt", "horizon", "semi",
        "s_qp", "s_qv", "s_qvp", "s_rd", "s_flt", "s_wka", "s_pv", "npv",
        "y_flt", "y_quad", "y_check", "y_wk", "a_wk", "delay",
        "s_pvt", "npvt", "s_lag", "nlag", "a_lag", "s_pend", "npend",
        "damper0", "active0", "tyre0")] + [
        ("m_ptr", _P), ("m_row", _P), ("m_val", _P)] + [
        (name, ctypes.c_double) for name in (
            "c0", "c1", "fmax", "inv_dt", "energy_w", "penalty")] + [
        (name, _P) for name in (
            "S", "Y", "quad_scale", "W", "check_thr", "terms", "reward", "road", "k",
            "obs_lo", "obs_hi", "preview", "noise", "fifo", "preview_true", "end_k")]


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
    """The native per-step arithmetic of an :class:`~busuq.envs.episode.EpisodeCore`.

    Holds a ``busuq_core`` struct pointing at the core's own NumPy arrays (which the core
    never reallocates) and the two C functions. :meth:`controls` and :meth:`observe` do what
    the core's documented NumPy expressions do, in one C call each.

    Args:
        core: the episode core; its arrays must stay the same objects for its lifetime.
    """

    def __init__(self, core: Any) -> None:
        lib = library("_episode")
        f_ctrl = lib.busuq_core_controls
        f_ctrl.restype = _I64
        f_ctrl.argtypes = [_P, _P, _P, _I64, _P, _I64, _P]
        f_obs = lib.busuq_core_observe
        f_obs.restype = _I64
        f_obs.argtypes = [_P, _P, _I64, _P, _I64, _P, _I64, _P, _P, _P, _P, _P]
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
        st.obs_dim, st.horizon = core.obs_dim, core.horizon
        st.nflt = core.S[:, sc["filter"]].shape[1]
        st.semi = int(core.semi)
        st.s_qp, st.s_qv, st.s_qvp = start(sc["qpos"]), start(sc["qvel"]), start(sc["qvel_prev"])
        st.s_rd, st.s_flt, st.s_wka = start(sc["road"]), start(sc["filter"]), start(sc["wk_act"])
        st.npv = core.speed_preview.shape[2]  # the speed, then the preview
        st.s_pv = int(sc["speed"]) if st.npv else 0
        st.y_flt, st.y_quad, st.y_check, st.y_wk = (start(yc["filter"]), start(yc["quad"]),
                                                    start(yc["check"]), start(yc["wk"]))
        wk_act = np.asarray(core.bus.index.wk_act)
        if wk_act.size != 9 or not np.array_equal(wk_act, wk_act[0] + np.arange(9)):
            raise ValueError("native episode core needs the model's 9 W_k filter activations")
        st.a_wk = int(wk_act[0])
        st.delay = int(core.delay_steps)
        for s_name, size in (("preview_true", "npvt"), ("lag", "nlag"), ("pending", "npend")):
            sl = sc[s_name]
            setattr(st, {"preview_true": "s_pvt", "lag": "s_lag", "pending": "s_pend"}[s_name],
                    int(sl.start))
            setattr(st, size, int(sl.stop - sl.start))
        lag_act = np.asarray(core.bus.index.lag_act)
        if st.nlag:
            if lag_act.size != 4 or not np.array_equal(lag_act, lag_act[0] + np.arange(4)):
                raise ValueError("native episode core needs 4 consecutive lag activations")
            st.a_lag = int(lag_act[0])
        st.damper0, st.active0 = first4(core.damper_sl), first4(core.active_sl)
        st.tyre0 = first4(core.tyre_sl)
        st.m_ptr = _address(self.m_ptr, np.int64)
        st.m_row = _address(self.m_row, np.int64)
        st.m_val = _address(self.m_val, f64)
        st.c0, st.c1, st.fmax = core.c0, core.c1, core.s.max_active_force_n
        st.inv_dt, st.energy_w, st.penalty = core.inv_dt, core._energy, core._penalty
        for name in ("S", "Y", "quad_scale", "check_thr", "terms", "reward", "road",
                     "fifo", "preview_true"):
            setattr(st, name, _address(getattr(core, name), f64))
        st.preview = _address(core.speed_preview, f64)
        st.end_k = _address(core.end_k, np.int64)
        st.noise = (None if core.sensor_noise is None
                    else _address(core.sensor_noise, f64))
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
                act_ptr: int, act_stride: int, road_ptr: int, a_ptr: int | None, obs_ptr: int,
                term_ptr: int, trunc_ptr: int) -> int:
        """``busuq_core_observe``; returns the number of rows with a non-finite state."""
        return self._f_obs(self._ptr, qpos_ptr, qpos_stride, qvel_ptr, qvel_stride, act_ptr,
                           act_stride, road_ptr, a_ptr, obs_ptr, term_ptr, trunc_ptr)
