"""busuq's native libraries, and the air-spring callbacks of ``_airspring.c``.

MuJoCo calls ``mjcb_act_bias`` for every actuator with ``biastype="user"`` (the spring force
law) and ``mjcb_act_dyn`` for every actuator with ``dyntype="user"`` (an orifice reservoir's
state, the env's actuator lags and its W_k comfort filter; one dispatcher,
``busuq_act_dyn``, tells them apart by their tags). busuq installs C functions (through
ctypes) rather than Python ones: they are faster (measured in docs/model.md), and they are
the only kind ``mujoco.rollout`` and ``mujoco.batch.Batch`` accept. The callbacks are
process-wide; they read all their constants from the model (``actuator_biasprm``,
``actuator_dynprm`` and the W_k filter's numeric field), so any number of bus models with
different masses share them.
Actuators of other models without busuq's tags get zero.

The two extensions (``busuq.envs._airspring``: force law, reservoir, a zero clock;
``busuq.envs._episode``: the env's per-step arithmetic) are loaded with :func:`library`,
which checks that they were compiled against the running MuJoCo.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
from typing import Any

import mujoco

_BIAS_FN = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int)


@functools.cache
def library(name: str = "_airspring") -> ctypes.CDLL:
    """The extension ``busuq.envs.<name>`` as a ctypes library (loaded once).

    Raises:
        ImportError: it is not built, or it was compiled against another MuJoCo version.
    """
    try:
        module = importlib.import_module(f"busuq.envs.{name}")
    except ImportError as exc:  # pragma: no cover - build problem
        raise ImportError(
            f"busuq's native extension {name} is not built; reinstall busuq "
            "(`pip install --no-build-isolation -e .` in the repository)"
        ) from exc
    lib = ctypes.CDLL(module.__file__)
    lib.busuq_mujoco_header_version.restype = ctypes.c_int
    compiled = lib.busuq_mujoco_header_version()
    running = mujoco.mj_version()
    if compiled != running:
        raise ImportError(
            f"busuq's native extension {name} was compiled against MuJoCo {compiled} but "
            f"MuJoCo {running} is running; reinstall busuq against this MuJoCo"
        )
    return lib


@functools.cache
def bias_callback() -> ctypes._CFuncPtr:
    """The C function ``busuq_airspring_bias`` as a ctypes function pointer."""
    return ctypes.cast(library().busuq_airspring_bias, _BIAS_FN)


@functools.cache
def dyn_callback() -> ctypes._CFuncPtr:
    """The C function ``busuq_act_dyn`` (reservoir, actuator lag and W_k filter dynamics)
    as a function pointer."""
    return ctypes.cast(library().busuq_act_dyn, _BIAS_FN)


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


def install(*, bias: bool = True, dynamics: bool = False) -> None:
    """Install the spring callback as ``mjcb_act_bias`` (with ``bias``) and the activation
    dynamics as ``mjcb_act_dyn`` (with ``dynamics``); idempotent.

    Raises:
        RuntimeError: another (non-busuq) callback is already installed there.
    """
    if bias:
        _install_one(bias_callback(), mujoco.get_mjcb_act_bias, mujoco.set_mjcb_act_bias,
                     "mjcb_act_bias")
    if dynamics:
        _install_one(dyn_callback(), mujoco.get_mjcb_act_dyn, mujoco.set_mjcb_act_dyn,
                     "mjcb_act_dyn")
