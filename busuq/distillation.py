"""Distil a privileged controller into a sensor policy (DAgger) on the native vector env.

:func:`distill` trains a :class:`~busuq.learned.LearnedPolicy` (the student: the sensors,
their history, its own past actions, the road preview where its env has one) to act as a
*teacher* that sees what no bus has: a model-based controller of
:data:`busuq.controllers.CONTROLLERS` with the full state, the road under the wheels and,
with ``design_mass="true"``, the exact mass. DAgger (Ross, Gordon & Bagnell 2011, *A
reduction of imitation learning and structured prediction to no-regret online learning*,
AISTATS): in iteration ``i`` each of the ``n_envs`` buses drives one episode, a fraction
``beta_i = beta_decay^i`` of them (all in iteration 0) with the teacher's actions and the
others with the student's; every visited step is labelled with the teacher's action, the
labelled steps are added to a dataset (the newest ``buffer_samples`` kept), and the student
is fitted to it by mean squared error (Adam, mini-batches). The student learns the
teacher's actions on the states its own actions lead to.

One env serves both: it is built with the teacher's privileged entries
(``observe_full_state``, the exact mass), and the student is handed the entries its own env
has (:meth:`Distiller.student_obs`: the sensors, the preview, and with
``observe_mass`` a mass estimate with the student's own noise), so the policy observes at
training exactly what it observes when deployed.

Reset seeds: episode ``j`` of iteration ``i`` is reset with ``100,000 seed + 1,000 i + j``
(below :data:`busuq.training.TRAIN_SEED_LIMIT`); the held-out episodes that measure the
imitation loss use ``HELDOUT_SEED_BASE + j``, also below it and disjoint from both.

What runs where: the rollouts (one episode per bus, the student and the teacher acting in
the native vector env) are the costly part; the fit (Adam on the dataset) and the
checkpoints stay in the calling process. With ``rollout_groups=G`` each iteration's buses
(and the held-out episodes) are split into ``G`` contiguous groups, each a task
(:func:`rollout_group`: a fresh Distiller of that group's size with the student's current
weights, on one torch and one BLAS thread) run in order in this process, or with
``workers`` / ``scheduler`` on Dask (:func:`busuq.uq.dask_client`) in parallel; the groups'
samples are joined in group order. The weights depend on ``G`` (a teacher that solves its
batch together, the MPC, gives other bits for other batches, and an MPC keeps solver
state between rollouts, which a fresh Distiller per task drops), not on where the groups
ran: Dask gives the serial run's weights with the same ``G``, bit for bit. ``G=1`` without
Dask is the single vector env of ``n_envs`` buses, as before.

Outputs in ``out``: ``config.json`` + ``policy.pt`` (the policy, :mod:`busuq.learned`),
``progress.csv`` (per iteration: wall time, fit loss, held-out loss, the W_k RMS of the
student's and the teacher's episodes), and ``checkpoints/`` (the state after the last
iteration: weights, optimiser, dataset, log) from which ``resume=True`` continues; a
resumed run gives the same weights as one without the interruption.
"""

from __future__ import annotations

import contextlib
import csv
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from busuq.learned import (
    FeatureSpec,
    LearnedPolicy,
    feature_scaling,
    policy_config,
    policy_env_kwargs,
    save_learned_policy,
    spec_dict,
)
from busuq.run_folder import clear_run_folder, prepare_run_folder
from busuq.utils.atomic import atomic_open, atomic_path, interrupts_deferred, nan_to_none
from busuq.utils.textio import read_json
from busuq.utils.validation import check_count, check_number

__all__ = ["HELDOUT_SEED_BASE", "RANDOMISED", "Distiller", "check_randomise", "distill",
           "draw_realism", "reset_seeds"]

#: First reset seed of the held-out episodes (below ``2**31``, above every
#: ``100,000 seed + 1,000 i + j`` of a training seed below 20,000).
HELDOUT_SEED_BASE = 2_000_000_000
#: Training seeds allowed: ``100,000 seed + 1,000 i + j`` stays below HELDOUT_SEED_BASE.
MAX_SEED = 19_999
#: Added to the normalised sample weights of the fit (a coefficient still counts a little
#: where the deflection rate, and with it the damper force, is near 0).
WEIGHT_FLOOR = 0.05
_LOG_COLUMNS = ("iteration", "wall_s", "beta", "samples", "fit_loss", "heldout_loss",
                "student_wk_rms_mps2", "teacher_wk_rms_mps2", "student_terminated")


def reset_seeds(seed: int, iteration: int, n_envs: int) -> list[int]:
    """Reset seeds of iteration ``iteration``'s episodes: ``100,000 seed + 1,000 i + j``."""
    check_count("seed", seed, 0, MAX_SEED)
    check_count("iteration", iteration, 0, 99)
    check_count("n_envs", n_envs, 1, 1000)
    return [100_000 * seed + 1000 * iteration + j for j in range(n_envs)]


#: Teacher options of the distillation itself (not of the controller).
TEACHER_OPTIONS = ("q_tyre_mass_exponent",)


def _teacher_class(teacher: str, options: dict[str, Any]) -> tuple[type, dict[str, Any]]:
    """The teacher's controller class and its own options (:data:`TEACHER_OPTIONS` applied).

    A full-state model-based teacher reads the as-built bus's actuator state and true road
    ahead from the full state (:func:`busuq.controllers.privileged.reading_true_state`): the
    student's actions drive the actuators of the buses it drives, so the teacher's own
    commands do not tell their state. On the ideal bus (no such entries) it is the
    controller itself.

    ``q_tyre_mass_exponent`` ``p`` schedules the tyre-load weight of a model-based
    controller's design on its design mass, ``q_tyre(m) = q_tyre (m / m_nom)^p``: the cost
    weighs the dynamic wheel load relative to the static tyre load ``F_t0(m)``, which
    weighs a light bus's wheel loads more per newton; ``p > 0`` shifts the design towards
    comfort on light buses and towards road holding on heavy ones.
    """
    from busuq.controllers import CONTROLLERS

    if teacher not in CONTROLLERS:
        raise ValueError(f"teacher={teacher!r} is not one of the controllers "
                         f"{sorted(CONTROLLERS)}")
    cls = CONTROLLERS[teacher]
    opts = dict(options)
    exponent = opts.pop("q_tyre_mass_exponent", None)
    if exponent is not None:
        p = check_number("q_tyre_mass_exponent", exponent, "", -10.0, 10.0)
        if not hasattr(cls, "_build"):
            raise ValueError(f"q_tyre_mass_exponent: teacher={teacher!r} is not a "
                             "model-based controller with a design mass")
        cls = _tyre_scheduled(cls, p)
    from busuq.controllers.lq import ModelBasedController
    from busuq.controllers.privileged import reading_true_state

    if issubclass(cls, ModelBasedController) and cls.observes_full_state:
        cls = reading_true_state(cls)
    return cls, opts


def _tyre_scheduled(cls: type, exponent: float) -> type:
    import dataclasses

    from busuq.controllers.scheduling import NOMINAL_MASS_KG

    class TyreScheduled(cls):  # type: ignore[misc, valid-type]
        __doc__ = (f"{cls.__name__} with q_tyre scaled by (m / {NOMINAL_MASS_KG:g} kg)^"
                   f"{exponent:g} in each design.")

        def _build(self, mass_kg: float) -> Any:
            weights = self.weights
            self.weights = dataclasses.replace(
                weights, q_tyre=weights.q_tyre * (mass_kg / NOMINAL_MASS_KG) ** exponent)
            try:
                return super()._build(mass_kg)
            finally:
                self.weights = weights

    TyreScheduled.__name__ = f"{cls.__name__}TyreScheduled"
    return TyreScheduled


def _teacher_requirements(teacher: str, options: dict[str, Any]) -> dict[str, Any]:
    cls, opts = _teacher_class(teacher, options)
    return dict(cls.env_requirements(**opts))


class Distiller:
    """The env, the teacher and the student of a distillation run.

    Args:
        teacher: a controller name of :data:`busuq.controllers.CONTROLLERS`.
        teacher_options: its options (``design_mass``, ``preview``, ...).
        env_kwargs: the student's env keywords (its action mode, preview, mass estimate;
            :func:`~busuq.learned.policy_env_kwargs`) and the training episodes' settings
            (``mass_dist``, ``episode_duration_s``, ...).
        features: the student's :class:`~busuq.learned.FeatureSpec`.
        hidden: the MLP's widths.
        n_envs: buses per iteration (one episode each).
        init_seed: torch seed of the student's initial weights.
    """

    def __init__(self, *, teacher: str, teacher_options: dict[str, Any] | None,
                 env_kwargs: dict[str, Any], features: FeatureSpec,
                 hidden: tuple[int, ...], n_envs: int, init_seed: int = 0) -> None:
        from busuq.envs.vector_env import BusAirSuspensionVectorEnv

        self.teacher_name = teacher
        self.teacher_options = dict(teacher_options or {})
        req = _teacher_requirements(teacher, self.teacher_options)
        student_kw = dict(env_kwargs)
        for key in ("action_mode", "preview", "preview_distance_m", "preview_points"):
            if key in req and key in student_kw and req[key] != student_kw[key]:
                raise ValueError(f"teacher={teacher!r} needs {key}={req[key]!r}; the student's "
                                 f"env has {key}={student_kw[key]!r}")
            if key in req and key not in student_kw:
                # the student acts in the env the teacher needs (and is saved with it)
                student_kw[key] = req[key]
        self.student_env = policy_env_kwargs(student_kw)  # refuses privileged settings
        self.mass_noise_std_kg = 0.0
        priv = {**student_kw, **req}
        if student_kw.get("observe_mass"):
            # the teacher may need the exact mass; the student gets its own noisy estimate
            if float(req.get("mass_noise_std_kg", 0.0)) > 0.0:
                raise ValueError(
                    f"teacher_options={self.teacher_options!r} give the teacher a noisy mass "
                    f"estimate (mass_noise_std_kg={req['mass_noise_std_kg']} kg) and the "
                    f"student observes its own: the student's estimate would carry both "
                    f"errors; use design_mass='true' or 'nominal' for the teacher")
            self.mass_noise_std_kg = float(student_kw["mass_noise_std_kg"])
            priv["mass_noise_std_kg"] = 0.0
        self.env_kwargs = priv
        self.n_envs = check_count("n_envs", n_envs, 1, 1000)
        self.venv = BusAirSuspensionVectorEnv(self.n_envs, **priv)
        self._teacher_cls, self._teacher_opts = _teacher_class(teacher, self.teacher_options)
        self.teacher = self._teacher_cls(self.venv, **self._teacher_opts)
        u = self.venv
        self.config = policy_config(student_kw, features, hidden, init_seed)
        self.student = LearnedPolicy(self.config)
        # where the student's entries lie in the privileged observation
        self._gather = self._gather_index(u.obs_slices)
        self._mass_col = (self.student.layout["mass_estimate_kg"].start
                          if "mass_estimate_kg" in self.student.layout else None)
        self.horizon = u.settings.horizon
        self.semi = u.settings.action_mode == "semi_active"
        self._extra: dict[int, Any] = {}
        #: seconds spent, summed over rollouts: the env's reset and steps, the teacher's and
        #: the student's predictions (features and network); ``bus_steps`` the steps made
        self.timing = {"env_s": 0.0, "teacher_s": 0.0, "student_s": 0.0, "bus_steps": 0}

    def _gather_index(self, priv_layout: dict[str, slice]) -> NDArray[np.int64]:
        idx = np.zeros(self.student.obs_dim, dtype=np.int64)
        for name, sl in self.student.layout.items():
            src = priv_layout[name]
            idx[sl] = np.arange(src.start, src.stop)
        return idx

    def student_obs(self, obs: NDArray, mass_noise_kg: NDArray | None) -> NDArray:
        """The student's observation ``(n, d)`` from the privileged one ``(n, D)``."""
        return self._student_obs(obs, self._gather, mass_noise_kg)

    def _student_obs(self, obs: NDArray, gather: NDArray, mass_noise_kg: NDArray | None
                     ) -> NDArray:
        o = obs[:, gather]
        if self._mass_col is not None and mass_noise_kg is not None:
            o = o.copy()
            o[:, self._mass_col] += mass_noise_kg
        return o

    def env(self, n: int) -> Any:
        """A vector env of ``n`` buses with the run's settings (``n_envs``: the run's own)."""
        from busuq.envs.vector_env import BusAirSuspensionVectorEnv

        if n == self.n_envs:
            return self.venv
        if n not in self._extra:
            self._extra[n] = BusAirSuspensionVectorEnv(n, **self.env_kwargs)
        return self._extra[n]

    def _parts(self, n: int, realism: list[dict[str, Any]] | None,
               counts: list[int] | None = None) -> list[_Part]:
        """The envs of a rollout of ``n`` buses: the run's own env and teacher, or one env
        per entry of ``realism`` (its realism arguments on top of the run's) with its own
        teacher, ``counts`` buses each in order (default: split evenly,
        :func:`numpy.array_split`)."""
        if not realism:
            venv = self.env(n)
            return [_Part(venv, self.teacher, self._gather, slice(0, n), False)]
        from busuq.envs.vector_env import BusAirSuspensionVectorEnv

        if counts is None:
            counts = [len(r) for r in np.array_split(np.arange(n), len(realism))]
        if len(counts) != len(realism) or sum(counts) != n:
            raise ValueError(f"realism_counts={counts!r}: expected {len(realism)} counts "
                             f"summing to the {n} buses")
        parts, start = [], 0
        for draw, size in zip(realism, counts, strict=True):
            if size == 0:
                continue
            venv = BusAirSuspensionVectorEnv(int(size), **{**self.env_kwargs, **draw})
            teacher = self._teacher_cls(venv, **self._teacher_opts)
            parts.append(_Part(venv, teacher, self._gather_index(venv.obs_slices),
                               slice(start, start + size), True))
            start += size
        return parts

    def close(self) -> None:
        for v in (self.venv, *self._extra.values()):
            v.close()

    def rollout(self, seeds: list[int], teacher_rows: NDArray[np.bool_], *,
                stride: int = 1, rng: np.random.Generator | None = None,
                mass_noise_kg: NDArray | None = None,
                realism: list[dict[str, Any]] | None = None,
                realism_counts: list[int] | None = None) -> dict[str, Any]:
        """One episode per bus; the rows ``teacher_rows`` driven by the teacher.

        ``realism``: the buses split into groups, each on an env with these realism
        arguments (domain randomisation; None: the run's env).

        Returns the student's features and the teacher's actions of every ``stride``-th
        step (``"x"``, ``"y"``), the per-episode W_k RMS (``"wk_rms"``), which rows
        terminated (``"terminated"``), the loss of the student's own actions on the
        steps it drove (``"student_loss"``, weighted as in the fit) and those squared
        errors and their raw weights (``"errors"``, ``"error_weights"``). In semi-active
        mode the weights are the squared extension rates the teacher realises its forces
        with (its ``extension_rate``: the true one where the observed rate is a leaky
        integral). With ``observe_mass`` the student's mass-estimate error per bus is
        ``mass_noise_kg`` ``(n,)`` if given, else drawn from ``rng``. ``realism_counts``:
        the buses on each entry of ``realism``, in order (default: the buses split evenly,
        :func:`numpy.array_split`).
        """
        n = len(seeds)
        parts = self._parts(n, realism, realism_counts)
        student = self.student
        noise = None
        if self._mass_col is not None and mass_noise_kg is not None:
            noise = np.asarray(mass_noise_kg, float)
        elif self._mass_col is not None:
            g = rng if rng is not None else np.random.default_rng(seeds[0])
            noise = self.mass_noise_std_kg * g.standard_normal(n)
        clock = time.perf_counter
        tm = self.timing
        t0 = clock()
        obs = [p.venv.reset(seed=list(seeds[p.rows]))[0] for p in parts]
        tm["env_s"] += clock() - t0
        start = np.ones(n, dtype=bool)
        alive = np.ones(n, dtype=bool)
        wk2 = np.zeros(n)
        steps = np.zeros(n)
        term_any = np.zeros(n, dtype=bool)
        xs, ys, ws = [], [], []
        errs, errw = [], []
        for k in range(self.horizon):
            t0 = clock()
            so = [p_obs[:, p.gather] for p, p_obs in zip(parts, obs, strict=True)]
            so = self._student_obs(so[0] if len(so) == 1 else np.concatenate(so),
                                   np.arange(student.obs_dim), noise)
            feats = student.features(so, start)
            a_s = student.forward(feats)
            t1 = clock()
            a_t = [np.asarray(p.teacher.predict(p_obs, episode_start=start[p.rows],
                                                deterministic=True)[0], np.float32)
                   for p, p_obs in zip(parts, obs, strict=True)]
            a_t = a_t[0] if len(a_t) == 1 else np.concatenate(a_t)
            t2 = clock()
            tm["student_s"] += t1 - t0
            tm["teacher_s"] += t2 - t1
            act = np.where(teacher_rows[:, None], a_t, a_s)
            student.remember_actions(act)
            if self.semi:
                rate = [p.rate(p_obs) for p, p_obs in zip(parts, obs, strict=True)]
                rate = rate[0] if len(rate) == 1 else np.concatenate(rate)
            if k % stride == 0:
                xs.append(feats[alive])
                ys.append(a_t[alive])
                ws.append(rate[alive] ** 2 if self.semi else
                          np.ones((int(alive.sum()), 4), np.float32))
            drv = alive & ~teacher_rows
            if drv.any():
                errs.append((a_s[drv] - a_t[drv]) ** 2)
                errw.append(rate[drv] ** 2 if self.semi else np.ones_like(errs[-1]))
            t0 = clock()
            term, trunc, wk = (np.zeros(n, dtype=bool), np.zeros(n, dtype=bool),
                               np.zeros(n))
            for i, p in enumerate(parts):
                obs[i], _, term[p.rows], trunc[p.rows], info = p.venv.step(act[p.rows])
                wk[p.rows] = info["wk_accel_mps2"]
            tm["env_s"] += clock() - t0
            tm["bus_steps"] += n
            wk2 += alive * wk ** 2
            steps += alive
            term_any |= alive & term
            alive &= ~(term | trunc)
            start = np.zeros(n, dtype=bool)
            if not alive.any():
                break
        for p in parts:
            if p.own:
                p.venv.close()
        empty = np.zeros((0, 4), np.float32)
        return {"x": np.concatenate(xs), "y": np.concatenate(ys),
                "w": np.concatenate(ws).astype(np.float32),
                "wk_rms": np.sqrt(wk2 / np.maximum(steps, 1)), "terminated": term_any,
                "student_loss": _weighted_loss(errs, errw),
                "errors": np.concatenate(errs) if errs else empty,
                "error_weights": np.concatenate(errw) if errw else empty}


class _Part:
    """One env of a rollout, its teacher, where the student's entries lie in its
    observation (``gather``) and its buses' rows in the batch; ``own``: the rollout built
    it (and closes it)."""

    def __init__(self, venv: Any, teacher: Any, gather: NDArray, rows: slice,
                 own: bool) -> None:
        self.venv, self.teacher, self.gather, self.rows, self.own = (venv, teacher, gather,
                                                                     rows, own)
        self._rate = venv.obs_slices["deflection_rate_mps"]

    def rate(self, obs: NDArray) -> NDArray:
        """The extension rates the teacher realises its forces with ``(n, 4)``."""
        if hasattr(self.teacher, "extension_rate"):
            return self.teacher.extension_rate(obs)
        return obs[:, self._rate]


def _weighted_loss(errs: list[NDArray], weights: list[NDArray]) -> float:
    """The fit's loss (:func:`_fit`) of squared errors with their raw weights; nan if none."""
    if not errs:
        return float("nan")
    e, w = np.concatenate(errs), np.concatenate(weights).astype(np.float64)
    w = w / max(float(np.mean(w)), 1e-30) + WEIGHT_FLOOR
    return float(np.sum(w * e) / np.sum(w))


def rollout_group(spec: dict[str, Any], weights: dict[str, Any], seeds: list[int],
                  teacher_rows: NDArray[np.bool_], stride: int,
                  mass_noise_kg: NDArray | None,
                  realism: list[dict[str, Any]] | None = None,
                  realism_counts: list[int] | None = None) -> dict[str, Any]:
    """One group's rollout (:meth:`Distiller.rollout`) with the student's ``weights``: a
    task of a grouped iteration, run in this process or on a Dask worker.

    ``spec`` holds :class:`Distiller`'s arguments (``features`` as
    :func:`~busuq.learned.spec_dict`). The Distiller is built afresh for each task (about
    0.1 s), so that nothing of an earlier rollout reaches this one (an MPC teacher's OSQP
    solvers keep their state from one solve to the next), and the rollout runs on one
    torch and one BLAS thread (:func:`busuq.evaluation.one_blas_thread`): the same bits in
    this process and on any worker. Returns the rollout and the seconds it spent
    (``"timing"``). ``realism``, ``realism_counts``: this group's buses' realism draws
    (:meth:`Distiller.rollout`).
    """
    import torch

    from busuq.evaluation import one_blas_thread
    from busuq.learned import FeatureSpec

    d = Distiller(**{**spec, "features": FeatureSpec(**spec["features"]),
                     "hidden": tuple(spec["hidden"])}, n_envs=len(seeds))

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        d.student.net.load_state_dict(weights)
        before = dict(d.timing)
        with one_blas_thread():  # the teacher's solves: the same bits here and on a worker
            ro = d.rollout(seeds, teacher_rows, stride=stride, mass_noise_kg=mass_noise_kg,
                           realism=realism, realism_counts=realism_counts)
    finally:
        torch.set_num_threads(threads)
        d.close()
    ro["timing"] = {k: d.timing[k] - before[k] for k in before}
    return ro


class _GroupedRollouts:
    """The rollouts of a run in ``groups`` groups of buses (``groups=1``: the Distiller's
    own rollout, the historical numbers), serially or on Dask.

    Each group is a :func:`rollout_group` task with the current student's weights; the
    groups' samples are concatenated in group order, so a run's numbers depend on
    ``groups`` (the teachers' batched solvers see other batches) but not on where the
    groups ran.
    """

    def __init__(self, d: Distiller, spec: dict[str, Any], groups: int, client: Any) -> None:
        self.d, self.spec, self.groups, self.client = d, spec, groups, client

    def __call__(self, seeds: list[int], teacher_rows: NDArray[np.bool_], stride: int,
                 rng: np.random.Generator, realism: list[dict[str, Any]] | None = None
                 ) -> dict[str, Any]:
        d = self.d
        if self.groups == 1 and self.client is None:
            return d.rollout(seeds, teacher_rows, stride=stride, rng=rng, realism=realism)
        n = len(seeds)
        noise = (d.mass_noise_std_kg * rng.standard_normal(n) if d._mass_col is not None
                 else None)
        weights = {k: v.detach().clone() for k, v in d.student.net.state_dict().items()}
        parts = [p for p in np.array_split(np.arange(n), min(self.groups, n)) if p.size]
        # each bus keeps the realism draw it has in one batch (the draws split the buses
        # evenly, in order); a group gets the draws of its buses with their counts
        draw_of = (np.repeat(np.arange(len(realism)), [len(r) for r in np.array_split(
            np.arange(n), len(realism))]) if realism else None)
        args = []
        for p in parts:
            real = counts = None
            if draw_of is not None:
                idx, counts_a = np.unique(draw_of[p], return_counts=True)
                real = [realism[int(i)] for i in idx]
                counts = [int(c) for c in counts_a]
            args.append((self.spec, weights, [seeds[i] for i in p], teacher_rows[p], stride,
                         None if noise is None else noise[p], real, counts))
        if self.client is None:
            outs = [rollout_group(*a) for a in args]
        else:
            futures = [self.client.submit(rollout_group, *a, pure=False) for a in args]
            outs = self.client.gather(futures)
        for o in outs:
            for k, v in o["timing"].items():
                d.timing[k] += v
        errs = [o["errors"] for o in outs if o["errors"].size]
        errw = [o["error_weights"] for o in outs if o["errors"].size]
        return {"x": np.concatenate([o["x"] for o in outs]),
                "y": np.concatenate([o["y"] for o in outs]),
                "w": np.concatenate([o["w"] for o in outs]),
                "wk_rms": np.concatenate([o["wk_rms"] for o in outs]),
                "terminated": np.concatenate([o["terminated"] for o in outs]),
                "student_loss": _weighted_loss(errs, errw)}


def _fit(net: Any, opt: Any, x: NDArray, y: NDArray, w: NDArray, steps: int, batch: int,
         gen: Any) -> float:
    """``steps`` Adam steps of the weighted MSE on random mini-batches; the mean loss of the
    last 10 % of the steps.

    The loss is ``sum w (a - a_teacher)^2 / sum w`` with ``w = w_raw / mean(w_raw) +
    WEIGHT_FLOOR`` per sample and corner (``w_raw``: the squared deflection rate in
    semi-active mode, so that the fit matches the damper *force* ``c d'``, 1 in active
    mode, where the action is the force).
    """
    import torch

    X = torch.from_numpy(x)
    Y = torch.from_numpy(y)
    W = torch.from_numpy(w / max(float(np.mean(w)), 1e-30) + WEIGHT_FLOOR)
    m = X.shape[0]
    net.train()
    tail: list[float] = []
    for s in range(steps):
        idx = torch.randint(0, m, (min(batch, m),), generator=gen)
        wb = W[idx]
        loss = torch.sum(wb * (net(X[idx]) - Y[idx]) ** 2) / torch.sum(wb)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if s >= steps - max(1, steps // 10):
            tail.append(float(loss.detach()))
    net.eval()
    return float(np.mean(tail))


#: The realism arguments a distillation may randomise (:func:`draw_realism`).
RANDOMISED = ("actuator_time_constant_s", "actuator_delay_steps", "accel_noise_std_mps2",
              "wheel_accel_noise_std_mps2", "deflection_noise_std_m", "accel_bias_std_mps2",
              "wheel_accel_bias_std_mps2", "deflection_bias_std_m",
              "velocity_leak_time_constant_s", "preview_noise_std_m", "preview_bias_std_m",
              "preview_latency_s")


def check_randomise(randomise: dict[str, Any], env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The domain randomisation of :func:`distill`, checked: each name in
    :data:`RANDOMISED`, each range ``[lo, hi]`` with ``lo <= hi`` (``actuator_delay_steps``:
    a non-empty list of whole delays), and the env valid at both ends (ValueError naming
    the argument). Returns it as plain lists, sorted by name."""
    from busuq.envs.settings import EnvSettings

    if not isinstance(randomise, dict) or not randomise:
        raise ValueError(f"randomise={randomise!r}: expected a non-empty dict of realism "
                         f"arguments {list(RANDOMISED)} -> [lo, hi]")
    out: dict[str, Any] = {}
    for name in sorted(randomise):
        if name not in RANDOMISED:
            raise ValueError(f"randomise: {name!r} is not a randomised realism argument; "
                             f"allowed: {list(RANDOMISED)}")
        v = randomise[name]
        if name == "actuator_delay_steps":
            if not isinstance(v, (list, tuple)) or not v:
                raise ValueError(f"randomise[{name!r}]={v!r}: expected a non-empty list of "
                                 "delays (control periods) to choose from")
            vals = [check_count(f"randomise[{name!r}]", d, 0, 20) for d in v]
            ends = [min(vals), max(vals)]
        else:
            if not isinstance(v, (list, tuple)) or len(v) != 2:
                raise ValueError(f"randomise[{name!r}]={v!r}: expected [lo, hi]")
            lo = check_number(f"randomise[{name!r}][0]", v[0], "", 0.0, 1e9)
            hi = check_number(f"randomise[{name!r}][1]", v[1], "", lo, 1e9)
            vals = ends = [lo, hi]
        for end in ends:  # the env's own ranges (ValueError naming the argument)
            EnvSettings.from_kwargs(**{**env_kwargs, name: end})
        out[name] = list(vals)
    return out


def draw_realism(randomise: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One draw of the realism arguments of ``randomise`` (:func:`check_randomise`'s form):
    a uniform value in ``[lo, hi]`` per argument (a uniform choice from the list for
    ``actuator_delay_steps``), in name order, from ``rng``."""
    out: dict[str, Any] = {}
    for name in sorted(randomise):
        v = randomise[name]
        if name == "actuator_delay_steps":
            out[name] = int(v[int(rng.integers(len(v)))])
        else:
            out[name] = float(v[0] + (v[1] - v[0]) * rng.random())
    return out


def distill(*, teacher: str, teacher_options: dict[str, Any] | None = None,
            env_kwargs: dict[str, Any], out: str | Path, features: FeatureSpec | None = None,
            hidden: tuple[int, ...] = (256, 256), seed: int = 0, n_envs: int = 64,
            iterations: int = 12, beta_decay: float = 0.5, stride: int = 2,
            fit_steps: int = 1500, batch_size: int = 2048, learning_rate: float = 1e-3,
            final_learning_rate: float = 1e-4, buffer_samples: int = 1_000_000,
            heldout_episodes: int = 16, randomise: dict[str, Any] | None = None,
            randomise_groups: int = 4, resume: bool = False, overwrite: bool = False,
            max_wall_s: float | None = None, log: Callable[[str], None] | None = None,
            tags: dict[str, Any] | None = None, rollout_groups: int = 1,
            workers: int | None = None, scheduler: str | None = None,
            client: Any = None) -> dict[str, Any]:
    """Train a sensor policy by DAgger from a privileged teacher (module docstring).

    After every iteration the run's files are written together (Ctrl-C and SIGTERM wait
    for them, :func:`busuq.utils.atomic.interrupts_deferred`): the checkpoint,
    ``progress.csv`` and the policy with its ``config.json`` (``training.complete`` false
    until the last iteration), so the folder always describes the iterations done.

    Args:
        teacher: the teacher's controller name; ``teacher_options`` its options.
        env_kwargs: the student's env keywords and the training episodes' settings.
        out: output folder; it must not hold another training run
            (:func:`busuq.run_folder.prepare_run_folder`) unless ``resume`` or
            ``overwrite``.
        features: the student's features (default :class:`~busuq.learned.FeatureSpec`).
        hidden: the MLP's widths.
        seed: training seed in [0, 19,999] (reset seeds, torch).
        n_envs: buses (episodes) per iteration.
        iterations: DAgger iterations (the first driven by the teacher alone).
        beta_decay: the teacher drives a fraction ``beta_decay^i`` of iteration ``i``'s
            buses, in [0, 1].
        stride: keep every ``stride``-th step of an episode.
        fit_steps: Adam steps per iteration; ``batch_size`` samples each.
        learning_rate, final_learning_rate: the step size of the first and the last
            iteration (geometric in between, over ``iterations``).
        buffer_samples: the dataset keeps the newest this many samples.
        heldout_episodes: episodes (student acting, teacher labelling) for the held-out
            imitation loss after each iteration; 0: none.
        randomise: domain randomisation (:func:`draw_realism`): realism arguments of the
            env (:data:`RANDOMISED`) -> ``[lo, hi]`` (drawn uniformly; for
            ``actuator_delay_steps`` a list of the delays to choose from, uniformly). Each
            iteration splits its buses into ``randomise_groups`` groups, each with its own
            draw (generator ``[seed, iteration, 1]``) on top of ``env_kwargs`` and a teacher
            designed for it; the held-out episodes keep ``env_kwargs`` (comparable
            losses). None: every bus on ``env_kwargs``.
        randomise_groups: groups per iteration, in [1, n_envs].
        resume: continue the run in ``out`` from ``out/checkpoints`` (the same arguments;
            ``max_wall_s`` may differ, and ``iterations`` may be any number not below the
            iterations done: the run then ends there, with the learning-rate schedule of
            ``iterations`` for the iterations still to run).
        overwrite: replace the run in ``out`` (its files are removed once the arguments
            are checked).
        max_wall_s: stop after the iteration that passes this wall time, s, from this call's
            start (the policy and the checkpoint are saved; ``resume`` continues it).
        log: callback for messages (the start, then one line per iteration: ``iteration i
            of N``, the losses, the wall time and the time still to go).
        tags: JSON-able labels saved with the training record (e.g. the recipe's name).
        rollout_groups: run each iteration's episodes (and the held-out ones) as this many
            groups of buses, each its own vector env and teacher (``1``: one vector env of
            ``n_envs``). The groups' numbers differ from one batch's (the MPC teachers
            solve their batch together), so ``rollout_groups`` is a training argument
            (saved, checked on resume); the fit stays in this process.
        workers, scheduler, client: run the groups on Dask (:func:`busuq.uq.dask_client`),
            one task per group with the student's weights of that iteration: the same
            weights as the serial run with the same ``rollout_groups``, bit for bit.

    Returns:
        The saved policy's config (also ``out/config.json``, strict JSON: a value that
        does not exist, e.g. the student's W_k in iteration 0 where the teacher drives
        every bus, is None), with ``"training"``: the arguments, the per-iteration log and
        the wall time.
    """
    import torch

    check_count("seed", seed, 0, MAX_SEED)
    check_count("iterations", iterations, 1, 99)
    check_number("beta_decay", beta_decay, "", 0.0, 1.0)
    check_count("stride", stride, 1, 100)
    check_count("fit_steps", fit_steps, 1)
    check_count("batch_size", batch_size, 1)
    check_number("learning_rate", learning_rate, "", 0.0, 1.0, lo_open=True)
    check_number("final_learning_rate", final_learning_rate, "", 0.0, 1.0, lo_open=True)
    check_count("buffer_samples", buffer_samples, 1)
    check_count("heldout_episodes", heldout_episodes, 0, 1000)
    if max_wall_s is not None:
        check_number("max_wall_s", max_wall_s, "s", 0.0, float("inf"))
    if randomise is not None:
        randomise = check_randomise(randomise, env_kwargs)
        check_count("randomise_groups", randomise_groups, 1, n_envs)
    check_count("rollout_groups", rollout_groups, 1, n_envs)
    from busuq.uq import check_dask, dask_client

    check_dask(workers, scheduler)
    out = prepare_run_folder(out, resume=resume, overwrite=overwrite)
    say = log or (lambda _m: None)
    ckpt_dir = out / "checkpoints"
    spec = features or FeatureSpec()
    args = {"teacher": teacher, "teacher_options": dict(teacher_options or {}),
            "env_kwargs": dict(env_kwargs), "features": spec_dict(spec),
            "hidden": list(hidden), "seed": seed, "n_envs": n_envs,
            "iterations": iterations, "beta_decay": beta_decay, "stride": stride,
            "fit_steps": fit_steps, "batch_size": batch_size,
            "learning_rate": learning_rate, "final_learning_rate": final_learning_rate,
            "buffer_samples": buffer_samples, "heldout_episodes": heldout_episodes}
    if randomise is not None:  # (absent otherwise: the records of earlier runs hold)
        args.update(randomise=randomise, randomise_groups=randomise_groups)
    if rollout_groups != 1:  # (absent: one group, as runs saved before the option)
        args["rollout_groups"] = rollout_groups
    args = json.loads(json.dumps(args))  # JSON-able and as it is saved
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the env's batch runs on the cores
    dask = workers is not None or scheduler is not None or client is not None
    stack = contextlib.ExitStack()
    try:
        c = stack.enter_context(dask_client(workers, scheduler, client)) if dask else None
        d = Distiller(teacher=teacher, teacher_options=teacher_options,
                      env_kwargs=env_kwargs, features=spec, hidden=tuple(hidden),
                      n_envs=n_envs, init_seed=seed)
        rollouts = _GroupedRollouts(
            d, {"teacher": teacher, "teacher_options": dict(teacher_options or {}),
                "env_kwargs": dict(env_kwargs), "features": spec_dict(spec),
                "hidden": list(hidden), "init_seed": seed}, rollout_groups, c)
        net = d.student.net
        opt = torch.optim.Adam(net.parameters(), lr=learning_rate)
        gen = torch.Generator().manual_seed(seed)
        run = _RunState(d.student.n_features)
        if resume:
            run = _resume(ckpt_dir, args, net, opt, gen)
            say(f"resuming after iteration {run.first} of {iterations} "
                f"({run.data_x.shape[0]} samples)")
        elif overwrite:
            removed = clear_run_folder(out)
            if removed:
                say(f"overwriting the run in {out} ({', '.join(removed)})")
        say(f"training: {teacher} teaches a sensor policy, {iterations} DAgger iterations "
            f"of {n_envs} episodes, into {out}")
        heldout = [HELDOUT_SEED_BASE + j for j in range(heldout_episodes)]
        t0 = time.perf_counter()
        teacher_wk = None
        if run.first == 0 and heldout_episodes:  # the untrained student, for the record
            say(f"the untrained student on {heldout_episodes} held-out episodes")
            initial_loss = _heldout(rollouts, heldout, seed)["student_loss"]
        elif run.rows:
            initial_loss = run.rows[0].get("heldout_loss_initial", float("nan"))
        else:
            initial_loss = float("nan")
        for it in range(run.first, iterations):
            if (max_wall_s is not None and it > run.first
                    and time.perf_counter() - t0 > max_wall_s):
                say(f"stopping after {it} of {iterations} iterations: {max_wall_s:g} s wall "
                    f"time passed (resume the run to finish it)")
                break
            beta = beta_decay ** it
            n_t = int(round(beta * n_envs))
            say(f"iteration {it + 1} of {iterations}: {n_envs} episodes, {n_t} driven by "
                f"the teacher")
            rng = np.random.default_rng([seed, it])
            teacher_rows = np.zeros(n_envs, dtype=bool)
            teacher_rows[rng.permutation(n_envs)[:n_t]] = True
            t_it = time.perf_counter()
            before = dict(d.timing)
            draws = None
            if randomise is not None:
                g_dr = np.random.default_rng([seed, it, 1])
                draws = [draw_realism(randomise, g_dr) for _ in range(randomise_groups)]
            ro = rollouts(reset_seeds(seed, it, n_envs), teacher_rows, stride, rng,
                          realism=draws)
            t_roll = time.perf_counter() - t_it
            if it == 0 and not resume:  # the standardisation of the features, once
                mean, std = feature_scaling(ro["x"])
                net.feature_mean.copy_(torch.from_numpy(mean))
                net.feature_std.copy_(torch.from_numpy(std))
            run.add(ro, buffer_samples)
            frac = it / max(iterations - 1, 1)
            lr = learning_rate * (final_learning_rate / learning_rate) ** frac
            for g in opt.param_groups:
                g["lr"] = lr
            t_fit = time.perf_counter()
            fit_loss = _fit(net, opt, run.data_x, run.data_y, run.data_w, fit_steps,
                            batch_size, gen)
            t_fit = time.perf_counter() - t_fit
            st_rows = ~teacher_rows
            row = {"iteration": it, "beta": beta, "samples": int(run.data_x.shape[0]),
                   "fit_loss": fit_loss,
                   "student_wk_rms_mps2": (float(ro["wk_rms"][st_rows].mean())
                                           if st_rows.any() else float("nan")),
                   "teacher_wk_rms_mps2": (float(ro["wk_rms"][teacher_rows].mean())
                                           if teacher_rows.any() else float("nan")),
                   "student_terminated": int(ro["terminated"][st_rows].sum())}
            if heldout_episodes:
                hd = _heldout(rollouts, heldout, seed)
                row["heldout_loss"] = hd["student_loss"]
                if teacher_wk is None:
                    teacher_wk = _heldout(rollouts, heldout, seed, teacher=True)["wk_rms"].mean()
                row["heldout_student_wk_rms_mps2"] = float(hd["wk_rms"].mean())
                row["heldout_teacher_wk_rms_mps2"] = float(teacher_wk)
            else:
                row["heldout_loss"] = float("nan")
            if it == 0:
                row["heldout_loss_initial"] = initial_loss
            if draws is not None:  # one JSON text (a column of progress.csv)
                row["realism_draws"] = json.dumps(draws, separators=(",", ":"))
            spent = {k: d.timing[k] - before[k] for k in before}
            row.update({"rollout_s": round(t_roll, 3), "fit_s": round(t_fit, 3),
                        "iteration_s": round(time.perf_counter() - t_it, 3),
                        "env_s": round(spent["env_s"], 3),
                        "teacher_s": round(spent["teacher_s"], 3),
                        "student_s": round(spent["student_s"], 3),
                        "bus_steps": int(spent["bus_steps"])})
            row["wall_s"] = round(run.wall_before + time.perf_counter() - t0, 1)
            run.rows.append(row)
            config = _config(d, args, run.rows, tags)
            with interrupts_deferred():  # the iteration's files, all of them or none
                _checkpoint(ckpt_dir, net, opt, gen, run.rows, it, args, row["wall_s"],
                            run.data_x, run.data_y, run.data_w)
                _write_progress(out / "progress.csv", run.rows)
                d.student.config = config
                save_learned_policy(d.student, out)
            elapsed = time.perf_counter() - t0
            left = elapsed / (it + 1 - run.first) * (iterations - it - 1)
            say(f"iteration {it + 1} of {iterations} done: {row['samples']} samples, fit "
                f"loss {fit_loss:.5f}, held-out loss {row['heldout_loss']:.5f}, student W_k "
                f"{row['student_wk_rms_mps2']:.4f} (teacher "
                f"{row['teacher_wk_rms_mps2']:.4f}); {row['wall_s']:.0f} s, "
                + ("finished" if it + 1 == iterations else f"about {_duration(left)} to go"))
        config = _config(d, args, run.rows, tags)
        with interrupts_deferred():
            d.student.config = config
            save_learned_policy(d.student, out)
        d.close()
        return read_json(out / "config.json")
    finally:
        stack.close()
        torch.set_num_threads(threads)


class _RunState:
    """What a distillation run carries from one iteration to the next: the log rows, the
    dataset (newest samples last) and where it starts."""

    def __init__(self, n_features: int) -> None:
        self.rows: list[dict[str, Any]] = []
        self.data_x = np.zeros((0, n_features), np.float32)
        self.data_y = np.zeros((0, 4), np.float32)
        self.data_w = np.zeros((0, 4), np.float32)
        self.first = 0
        self.wall_before = 0.0

    def add(self, ro: dict[str, Any], keep: int) -> None:
        """Append a rollout's samples, keeping the newest ``keep``."""
        self.data_x = np.concatenate([self.data_x, ro["x"]])[-keep:]
        self.data_y = np.concatenate([self.data_y, ro["y"]])[-keep:]
        self.data_w = np.concatenate([self.data_w, ro["w"]])[-keep:]


def _resume(ckpt_dir: Path, args: dict[str, Any], net: Any, opt: Any, gen: Any
            ) -> _RunState:
    """The state of the run checkpointed in ``ckpt_dir`` (its weights, optimiser and
    generator loaded into ``net``, ``opt``, ``gen``)."""
    import torch

    state_path = ckpt_dir / "state.pt"
    if not state_path.is_file():
        raise FileNotFoundError(f"resume: no checkpoint {state_path}")
    st = torch.load(state_path, map_location="cpu", weights_only=False)
    done = int(st["iteration"]) + 1
    diff = sorted(k for k in {*args, *st["args"]}
                  if k != "iterations" and st["args"].get(k) != args.get(k))
    if diff:
        raise ValueError(f"resume: the run in {ckpt_dir.parent} has other arguments {diff}")
    if args["iterations"] < done:
        raise ValueError(f"resume: iterations={args['iterations']} is below the "
                         f"{done} iterations the run in {ckpt_dir.parent} has done; allowed "
                         f"range [{done}, 99]")
    net.load_state_dict(st["net"])
    opt.load_state_dict(st["opt"])
    gen.set_state(st["gen"])
    buf = np.load(ckpt_dir / "buffer.npz")
    if "iteration" in buf.files and int(buf["iteration"]) != int(st["iteration"]):
        # the buffer is written first: a stop between the two files
        raise ValueError(
            f"resume: {ckpt_dir} holds the dataset of iteration "
            f"{int(buf['iteration'])} and the state of iteration {st['iteration']} "
            f"(the run stopped while saving); remove {ckpt_dir} and train again")
    run = _RunState(0)
    run.rows, run.first, run.wall_before = st["rows"], done, float(st["wall_s"])
    run.data_x, run.data_y, run.data_w = buf["x"], buf["y"], buf["w"]
    return run


def _config(d: Distiller, args: dict[str, Any], rows: list[dict[str, Any]],
            tags: dict[str, Any] | None) -> dict[str, Any]:
    """The policy's config with its training record after the iterations of ``rows``."""
    import torch

    wall = rows[-1]["wall_s"] if rows else 0.0
    done = rows[-1]["iteration"] + 1 if rows else 0
    training = {"method": "dagger", **(tags or {}), **args, "log": rows, "wall_s": wall,
                "iterations_done": done, "complete": done == args["iterations"],
                "torch_version": torch.__version__,
                "teacher_env_kwargs": {k: v for k, v in d.env_kwargs.items()
                                       if k != "params"}}
    return {**d.config, "training": nan_to_none(json.loads(json.dumps(training, default=str)))}


def _duration(seconds: float) -> str:
    """``"45 s"``, ``"9 min 30 s"``, ``"1 h 05 min"``."""
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _heldout(rollouts: _GroupedRollouts, seeds: list[int], seed: int, teacher: bool = False
             ) -> dict[str, Any]:
    """The held-out episodes (seeds fixed by the run) on as many buses as given."""
    rng = np.random.default_rng([seed, 10_000])
    rows = np.full(len(seeds), teacher)
    return rollouts(seeds, rows, 1, rng)


def _write_progress(path: Path, rows: list[dict[str, Any]]) -> None:
    cols = list(_LOG_COLUMNS) + sorted({k for r in rows for k in r} - set(_LOG_COLUMNS))
    with atomic_open(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([r.get(c, "") for c in cols])


def _checkpoint(ckpt_dir: Path, net: Any, opt: Any, gen: Any, rows: list, it: int,
                args: dict, wall_s: float, x: NDArray, y: NDArray, w: NDArray) -> None:
    import torch

    ckpt_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(ckpt_dir / "buffer.npz", suffix=".npz") as tmp:
        np.savez(tmp, x=x, y=y, w=w, iteration=np.int64(it))
    with atomic_path(ckpt_dir / "state.pt", suffix=".pt") as tmp:
        torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "gen": gen.get_state(),
                    "rows": rows, "iteration": it, "args": args, "wall_s": wall_s}, tmp)
