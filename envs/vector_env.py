"""Native vector env: N buses stepped in one batched MuJoCo call.

:class:`BusAirSuspensionVectorEnv` is a ``gymnasium.vector.VectorEnv`` over one
``mujoco.batch.Batch``: every simulation has its own sprung mass (per-simulation model
fields from :meth:`BusModel.mass_fields`, ``Batch.expand`` + ``set_const(ids)``) and its own
road; the episode logic is the single env's :class:`~busuq.envs.episode.EpisodeCore` with
N rows. Sub-env ``i`` seeded with ``seed + i`` gives, step by step, the same states,
observations and rewards as ``BusAirSuspensionEnv`` reset with ``seed + i`` (the physics is
bit-identical; observations and rewards agree to rounding, ~1e-15 relative).

For speed the batch runs the physics-only model (``make_bus(..., visual=False)``: no geoms,
sites, camera or light, the same trajectories), its steps run with MuJoCo's profiling clock
off (:data:`busuq.envs.timers.timers_off`; ``MjData.timer`` durations read 0), and the
buses that reset together have their roads synthesised together on the batch's threads
(:func:`busuq.envs.roads.iso8608_roads`).

Autoreset follows Gymnasium 1.x: ``autoreset_mode="NextStep"`` (the default, as Gymnasium's
own vector envs) resets a finished sub-env on the *next* ``step``, whose action for it is
ignored and which returns its first observation with reward 0 and
``terminated = truncated = False``; ``"SameStep"`` resets it in the same ``step`` and puts
the last observation and info in ``info["final_obs"]`` / ``info["final_info"]``.
``metadata["autoreset_mode"]`` declares the mode.

Stable-Baselines3's ``VecEnv`` API over the same-step mode is
:class:`busuq.training.SB3VecEnv` (``busuq.envs`` does not depend on SB3).
"""

from __future__ import annotations

import os
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from busuq.envs.episode import (
    RESET_WARNINGS,
    EpisodeCore,
    check_finite_state,
    load_actions,
    make_bus,
    raise_bad_action,
)
from busuq.envs.episode_native import address as _addr
from busuq.envs.episode_reference import REWARD_TERMS
from busuq.envs.model import check_diverged_userdata
from busuq.envs.settings import EnvSettings
from busuq.envs.timers import timers_off
from busuq.utils.validation import check_count

__all__ = ["BusAirSuspensionVectorEnv"]


class BusAirSuspensionVectorEnv(VectorEnv):
    """``num_envs`` buses of ``BusAirSuspension-v0`` in one ``mujoco.batch.Batch``.

    Args:
        num_envs: number of buses N (>= 1).
        autoreset_mode: ``"NextStep"`` (default) or ``"SameStep"`` (an
            :class:`gymnasium.vector.AutoresetMode` or its value).
        nthread: batch threads, >= 1 (default: the cpu count; at most N are used; results
            do not depend on it).
        **kwargs: the single env's keyword arguments (see
            :class:`~busuq.envs.bus_env.BusAirSuspensionEnv`); ``render_mode`` is not
            supported here.

    ``info`` holds, per key of the single env's ``info`` (its class docstring's Info
    table), the values of all buses stacked (``(N,)``, ``(N, 4)`` for ``wheel_load_n`` and
    ``deflection_m``), and the ``_key`` mask Gymnasium uses.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, *, autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 nthread: int | None = None, **kwargs: Any) -> None:
        n = check_count("num_envs", num_envs)
        if kwargs.pop("render_mode", None) is not None:
            raise ValueError("render_mode is not supported by the vector env; render a single "
                             "BusAirSuspension-v0")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is not one of "
                             "['NextStep', 'SameStep']") from None
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode={mode.value!r} is not supported; use "
                             "'NextStep' or 'SameStep'")
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.settings = EnvSettings.from_kwargs(**kwargs)
        self.num_envs = n
        self.bus = make_bus(self.settings, visual=False)  # never rendered
        self.model = self.bus.model
        self.frame_skip = self.settings.frame_skip
        self.core = EpisodeCore(self.settings, self.bus, n)
        nthread = (os.cpu_count() or 1) if nthread is None else check_count("nthread", nthread)
        self.batch = mjbatch.Batch(self.model, n, min(nthread, n))
        self._fields = {name: self.batch.expand(name)
                        for name in ("body_mass", "body_inertia", "actuator_biasprm")}
        self.single_action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        high = self.core.obs_high.astype(np.float32)
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.obs_slices = self.core.layout
        #: ``(P,)`` road preview positions relative to the front axle, m (empty without
        #: a preview; :func:`busuq.envs.settings.preview_distances_m`)
        self.preview_distances_m = self.core.preview_distances_m.copy()
        b = self.batch
        self._qpos, self._qvel = b.bind("qpos"), b.bind("qvel")
        self._ctrl, self._act = b.bind("ctrl"), b.bind("act")
        self._userdata, self._time = b.bind("userdata"), b.bind("time")
        self._nominal = self.bus.nominal_ctrl()
        self._rest_act = self.bus.rest_act()  # the lagged actuators' values at rest
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._needs_reset = np.zeros(n, dtype=bool)
        self._started = False
        self._true = np.ones(n, dtype=bool)
        self._term_keys = tuple(f"reward_{t}" for t in REWARD_TERMS)
        self._warn_ids = np.array([int(w) for w in RESET_WARNINGS])
        # step buffers and the addresses the native core writes to (the bound batch arrays
        # are live views of the batch's state, which lives as long as the batch)
        for name, arr in (("ctrl", self._ctrl), ("qpos", self._qpos), ("qvel", self._qvel),
                          ("act", self._act)):
            if arr.dtype != np.float64 or arr.strides[1] != 8:  # pragma: no cover - MuJoCo
                raise TypeError(f"the batch's {name} rows are not contiguous float64; the "
                                "native core cannot address them")
        dim = self.core.obs_dim
        self._a = np.zeros((n, 4))
        self._q1 = np.zeros((n, 4))
        self._obs = np.zeros((n, dim), np.float32)
        self._flags = np.zeros((2, n), dtype=bool)  # terminated, truncated
        ctrl_stride = self._ctrl.strides[0] // 8
        self._ctrl_args = (_addr(self._a), _addr(self._ctrl), ctrl_stride, None, n,
                           _addr(self._q1))
        self._obs_args = (_addr(self._qpos), self._qpos.strides[0] // 8, _addr(self._qvel),
                          self._qvel.strides[0] // 8, _addr(self._act),
                          self._act.strides[0] // 8, _addr(self._q1), _addr(self._a),
                          _addr(self._obs), _addr(self._flags[0]), _addr(self._flags[1]))

    @property
    def dt(self) -> float:
        """Control period, s."""
        return float(self.model.opt.timestep) * self.frame_skip

    # ------------------------------------------------------------------ resets
    def _reset_rows(self, rows: NDArray[np.int_], options: dict[str, Any] | None) -> None:
        core, b = self.core, self.batch
        opts = None
        if options:
            opts = [{k: (v[j] if np.ndim(v) else v) for k, v in options.items()}
                    for j in range(len(rows))]
        core.draw_episodes(rows, [self._rngs[i] for i in rows], opts, workers=b.nthread)
        fields = self.bus.mass_fields(core.mass_kg[rows])
        for name, value in fields.items():
            self._fields[name][rows] = value
        b.set_const(rows)
        b.reset(rows, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        self._ctrl[rows] = self._nominal
        if self.bus.lag is not None:
            self._act[rows] = self._rest_act
        b.forward(rows)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict]:
        """Reset every bus.

        Args:
            seed: ``None``, an int (sub-env ``i`` gets ``seed + i``) or one seed per bus.
            options: ``mass_kg``, ``road_class``, ``speed_mps``: a scalar for all buses or
                one value per bus.
        """
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: got {len(seeds)} seeds for {n} envs")
        if seed is not None or not self._started:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        rows = np.arange(n)
        self._reset_rows(rows, options)
        self._needs_reset[:] = False
        self._started = True
        return self.core.obs_rows(), self._infos()

    # ------------------------------------------------------------------ stepping
    def step(self, actions: Any) -> tuple[NDArray[np.float32], NDArray, NDArray, NDArray,
                                           dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        core, b = self.core, self.batch
        n = self.num_envs
        a = self._a
        load_actions(actions, a, (n, 4))
        bad = core.native.check_actions(self._ctrl_args[0], 4 * n)
        if bad:
            raise_bad_action(a.reshape(-1)[bad - 1])
        reset_rows = np.flatnonzero(self._needs_reset) if self._needs_reset.any() else None
        if reset_rows is None:
            ids = None
            core.native.controls(*self._ctrl_args)
            with timers_off:
                b.step(None, nstep=self.frame_skip)
            self._act[:, core.tyre_act_sl] = self._q1
        else:
            ids = np.flatnonzero(~self._needs_reset)
            q1_rows = core.controls(a[ids], self._ctrl, ids)
            if ids.size:
                with timers_off:
                    b.step(ids, nstep=self.frame_skip)
                act = self._act[ids]
                act[:, core.tyre_act_sl] = q1_rows
                self._act[ids] = act
            # the road at the end of the step (reset rows: at their current step)
            self._q1[...] = core.road_next()
        ud = self._userdata
        if ud[:, 0].any():
            check_diverged_userdata(np.asarray(ud))
        core.nonfinite = core.native.observe(*self._obs_args)
        obs, reward = self._obs.copy(), core.reward
        terminated, truncated = self._flags[0].copy(), self._flags[1].copy()
        warn = np.asarray(b.warning)[:, self._warn_ids, 1].sum(axis=1)
        if core.nonfinite or warn.any():
            rows = np.arange(n) if ids is None else ids
            bad = (warn[rows] > 0) | ~np.isfinite(core.S[rows]).all(axis=1)
            if bad.any():
                check_finite_state(np.asarray(self._qpos)[rows], np.asarray(self._qvel)[rows],
                                   bad.astype(int), float(np.max(self._time)), sims=rows)
        if reset_rows is not None:
            self._reset_rows(reset_rows, None)
            obs[reset_rows] = core.obs_rows(reset_rows)
            reward = reward.copy()
            reward[reset_rows] = 0.0
            terminated = terminated & ~self._needs_reset
            truncated = truncated & ~self._needs_reset
            core.terms[reset_rows] = 0.0
        else:
            reward = reward.copy()
        done = terminated | truncated
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._needs_reset = done
            return obs, reward, terminated, truncated, self._infos()
        # same-step autoreset
        infos = self._infos()
        if done.any():
            rows = np.flatnonzero(done)
            final_obs = np.empty(n, dtype=object)
            final_obs[rows] = list(obs[rows])
            final_info = {k: v.copy() for k, v in infos.items()}
            self._reset_rows(rows, None)
            obs[rows] = core.obs_rows(rows)
            infos = self._infos()
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return obs, reward, terminated, truncated, infos

    def _infos(self) -> dict[str, Any]:
        c = self.core
        t = self._true
        info: dict[str, Any] = {
            "mass_kg": c.mass_kg.copy(), "_mass_kg": t,
            "road_class": c.road_class.copy(), "_road_class": t,
            "speed_mps": c.speed_mps.copy(), "_speed_mps": t,
            "wk_accel_mps2": c.wk_accel.copy(), "_wk_accel_mps2": t,
            "wheel_load_n": c.wheel_load_n.copy(), "_wheel_load_n": t,
            "deflection_m": c.deflection_m.copy(), "_deflection_m": t,
        }
        for j, key in enumerate(self._term_keys):
            info[key] = c.terms[:, j].copy()
            info["_" + key] = t
        if c.route is not None:  # the speed now, and where the buses are
            for key, value in c.route_info().items():
                info[key] = value
                info["_" + key] = t
        return info

    def close_extras(self, **kwargs: Any) -> None:
        self.batch = None  # type: ignore[assignment]
