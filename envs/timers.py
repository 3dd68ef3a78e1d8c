"""MuJoCo's profiling clock off around busuq's own batch calls (:data:`timers_off`)."""

from __future__ import annotations

import ctypes
import functools
import threading
from typing import Any

import mujoco

from busuq.envs.native import library

_TIME_FN = ctypes.CFUNCTYPE(ctypes.c_double)


@functools.cache
def no_time_callback() -> ctypes._CFuncPtr:
    """The C function ``busuq_no_time`` (a clock that reads 0) as a ctypes function pointer."""
    return ctypes.cast(library().busuq_no_time, _TIME_FN)


class _TimersOff:
    """Context manager: MuJoCo's profiling timers off (``mjcb_time`` reads 0) inside it.

    MuJoCo fills ``MjData.timer`` by reading ``mjcb_time`` many times per ``mj_step``;
    MuJoCo's Python bindings install a real clock there, and for the small 7-DOF bus those
    reads are a measurable share of a step (docs/model.md, "MuJoCo's profiling clock").
    Inside this context ``mjcb_time`` is busuq's C clock that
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
