"""Native vector env: N buses stepped in one batched MuJoCo call, and an SB3 adapter.

:class:`BusAirSuspensionVectorEnv` is a ``gymnasium.vector.VectorEnv`` over one
``mujoco.batch.Batch``: every simulation has its own sprung mass (per-simulation model
fields from :meth:`BusModel.mass_fields`, ``Batch.expand`` + ``set_const(ids)``) and its own
road; the episode logic is the single env's :class:`~busuq.envs.bus_env.EpisodeCore` with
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

:func:`make_sb3_vec_env` adapts the same-step mode to Stable-Baselines3's ``VecEnv`` API
(``terminal_observation``, ``TimeLimit.truncated``, ``episode`` statistics in the infos);
SB3 is imported only when it is called.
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

from busuq.envs.bus_env import (
    _RESET_WARNINGS,
    REWARD_TERMS,
    EnvSettings,
    EpisodeCore,
    check_finite_state,
    load_actions,
    make_bus,
    raise_bad_action,
)
from busuq.envs.episode_native import address as _addr
from busuq.envs.model import check_diverged_userdata
from busuq.envs.timers import timers_off

__all__ = ["BusAirSuspensionVectorEnv", "make_sb3_vec_env"]


class BusAirSuspensionVectorEnv(VectorEnv):
    """``num_envs`` buses of ``BusAirSuspension-v0`` in one ``mujoco.batch.Batch``.

    Args:
        num_envs: number of buses N (>= 1).
        autoreset_mode: ``"NextStep"`` (default) or ``"SameStep"`` (an
            :class:`gymnasium.vector.AutoresetMode` or its value).
        nthread: batch threads (default: ``min(N, cpu count)``; results do not depend
            on it).
        **kwargs: the single env's keyword arguments (see
            :class:`~busuq.envs.bus_env.BusAirSuspensionEnv`); ``render_mode`` is not
            supported here.

    ``info`` holds, per key, an ``(N,)`` array (and the ``_key`` mask Gymnasium uses):
    ``mass_kg``, ``road_class``, ``speed_mps``, ``wk_accel_mps2`` and ``reward_<term>``.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, *, autoreset_mode: Any = AutoresetMode.NEXT_STEP,
                 nthread: int | None = None, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) \
                or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be an integer >= 1")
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
        n = int(num_envs)
        self.num_envs = n
        self.bus = make_bus(self.settings, visual=False)  # never rendered
        self.model = self.bus.model
        self.frame_skip = self.settings.frame_skip
        self.core = EpisodeCore(self.settings, self.bus, n)
        nthread = min(n, os.cpu_count() or 1) if nthread is None else int(nthread)
        self.batch = mjbatch.Batch(self.model, n, max(1, min(nthread, n)))
        self._fields = {name: self.batch.expand(name)
                        for name in ("body_mass", "body_inertia", "actuator_biasprm")}
        self.single_action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        high = self.core.obs_high.astype(np.float32)
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.obs_slices = self.core.layout
        b = self.batch
        self._qpos, self._qvel = b.bind("qpos"), b.bind("qvel")
        self._ctrl, self._act = b.bind("ctrl"), b.bind("act")
        self._userdata, self._time = b.bind("userdata"), b.bind("time")
        self._nominal = self.bus.nominal_ctrl()
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._needs_reset = np.zeros(n, dtype=bool)
        self._started = False
        self._true = np.ones(n, dtype=bool)
        self._term_keys = tuple(f"reward_{t}" for t in REWARD_TERMS)
        self._warn_ids = np.array([int(w) for w in _RESET_WARNINGS])
        # step buffers and the addresses the native core writes to (the bound batch arrays
        # are live views of the batch's state, which lives as long as the batch)
        for name, arr in (("ctrl", self._ctrl), ("qpos", self._qpos), ("qvel", self._qvel)):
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
                          self._qvel.strides[0] // 8, _addr(self._q1), _addr(self._a),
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
        }
        for j, key in enumerate(self._term_keys):
            info[key] = c.terms[:, j].copy()
            info["_" + key] = t
        return info

    def close_extras(self, **kwargs: Any) -> None:
        self.batch = None  # type: ignore[assignment]


def make_sb3_vec_env(num_envs: int = 1, *, seed: int | None = None,
                     obs_scale: NDArray | None = None, **kwargs: Any) -> Any:
    """An SB3 ``VecEnv`` of ``num_envs`` buses (the native batch, same-step autoreset).

    Args:
        num_envs: number of buses.
        seed: first reset seed (sub-env ``i`` gets ``seed + i``); ``None``: fresh entropy.
        obs_scale: optional ``(obs_dim,)`` divisors applied to observations (a policy's
            fixed input normalisation; ``None``: SI observations).
        **kwargs: env keyword arguments.
    """
    from stable_baselines3.common.vec_env import VecEnv

    class _SB3VecEnv(VecEnv):
        def __init__(self) -> None:
            self.venv = BusAirSuspensionVectorEnv(num_envs, autoreset_mode="SameStep",
                                                  **kwargs)
            dim = self.venv.core.obs_dim
            self.scale = (np.ones(dim, np.float32) if obs_scale is None
                          else np.asarray(obs_scale, np.float32).reshape(dim))
            high = self.venv.single_observation_space.high / self.scale
            obs_space = spaces.Box(-high, high, dtype=np.float32)
            super().__init__(num_envs, obs_space, self.venv.single_action_space)
            self._seed = seed
            self._actions: NDArray | None = None
            self._ret = np.zeros(num_envs)
            self._len = np.zeros(num_envs, dtype=np.int64)
            self.render_mode = None

        def reset(self) -> NDArray[np.float32]:
            obs, _ = self.venv.reset(seed=self._seed)
            self._seed = None
            self._ret[:] = 0.0
            self._len[:] = 0
            return obs / self.scale

        def step_async(self, actions: NDArray) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self) -> tuple:
            obs, rew, term, trunc, info = self.venv.step(self._actions)
            self._ret += rew
            self._len += 1
            done = term | trunc
            infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            if done.any():
                fin = info["final_obs"]
                for i in np.flatnonzero(done):
                    infos[i] = {"terminal_observation": fin[i] / self.scale,
                                "TimeLimit.truncated": bool(trunc[i] and not term[i]),
                                "episode": {"r": float(self._ret[i]), "l": int(self._len[i])},
                                "mass_kg": float(info["final_info"]["mass_kg"][i])}
                    self._ret[i] = 0.0
                    self._len[i] = 0
            return obs / self.scale, rew.astype(np.float32), done, infos

        def close(self) -> None:
            self.venv.close()

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._seed = seed
            return [None if seed is None else seed + i for i in range(self.num_envs)]

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name: str, *args: Any, indices: Any = None,
                       **kw: Any) -> list[Any]:
            return [getattr(self.venv, method_name)(*args, **kw)
                    for _ in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

    return _SB3VecEnv()
