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

import mujoco

_BIAS_FN = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int)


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


def install() -> None:
    """Install the callback as ``mjcb_act_bias`` (idempotent).

    Raises:
        RuntimeError: another (non-busuq) ``mjcb_act_bias`` is already installed.
    """
    fn = bias_callback()
    current = mujoco.get_mjcb_act_bias()
    if current is None or current is fn:
        if current is None:
            mujoco.set_mjcb_act_bias(fn)
        return
    addr = ctypes.cast(fn, ctypes.c_void_p).value
    try:
        cur_addr = ctypes.cast(current, ctypes.c_void_p).value
    except (TypeError, ctypes.ArgumentError):
        cur_addr = None
    if cur_addr != addr:
        raise RuntimeError(
            "another mjcb_act_bias callback is installed; busuq's air springs need their own "
            "(call mujoco.set_mjcb_act_bias(None) first)"
        )
