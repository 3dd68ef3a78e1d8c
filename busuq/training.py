"""Train suspension controllers with Stable-Baselines3 on the native vector env.

:class:`SB3VecEnv` (made by :func:`make_sb3_vec_env`) is Stable-Baselines3's ``VecEnv``
API over :class:`~busuq.envs.vector_env.BusAirSuspensionVectorEnv` (one batched MuJoCo
call per step, same-step autoreset). :func:`train` trains SAC, PPO or TD3 on it with
a fixed observation scaling (:data:`OBS_SCALE`: SI observations divided by typical
magnitudes, stored with the policy, so no running normaliser has to be pickled), and
writes ``DIR/model.zip`` (SB3 save format; the scaling folded into its first layers, so
``PPO.load(DIR/model.zip).predict(obs)`` takes the env's SI observations:
:func:`busuq.controllers.sb3.fold_obs_scale`), ``DIR/config.json`` (algorithm,
hyper-parameters, env keywords, seeds, scaling, time, ``complete``), checkpoints
``DIR/checkpoints/step_N.zip`` (scaled observations, for ``resume``) and a CSV progress log.
At every checkpoint the four are written together (Ctrl-C and SIGTERM wait for them), so
the folder always describes the steps done. Training seeds are below 2**31;
evaluation seeds (:data:`busuq.evaluation.EVAL_SEED_BASE`) are above, so evaluation roads
are disjoint from training roads.
"""

from __future__ import annotations

import csv
import io
import json
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from busuq.envs.vector_env import BusAirSuspensionVectorEnv
from busuq.run_folder import clear_run_folder, prepare_run_folder
from busuq.utils.atomic import (
    atomic_open,
    atomic_path,
    interrupts_deferred,
    nan_to_none,
    write_json,
)
from busuq.utils.textio import read_json, read_text
from busuq.utils.validation import check_choice, check_count, check_number

__all__ = ["ALGOS", "DEFAULT_TRAIN_ENV_KWARGS", "OBS_SCALE", "SB3VecEnv", "TRAIN_SEED_LIMIT",
           "make_sb3_vec_env", "obs_scale_for", "train"]

ALGOS = ("sac", "ppo", "td3")
#: Every env reset seed of a training run (``1000 seed + i``, ``i < n_envs``) is below this;
#: the evaluation seeds (:data:`busuq.evaluation.EVAL_SEED_BASE`) are above it.
TRAIN_SEED_LIMIT = 2**31

#: Typical magnitudes of the sensor observations (divisors), by observation entry.
OBS_SCALE: dict[str, float] = {
    "corner_accel_mps2": 1.0, "deflection_m": 0.01, "deflection_rate_mps": 0.1,
    "wheel_accel_mps2": 10.0, "corner_velocity_mps": 0.1, "body_qpos": 0.01,
    "wheel_qpos_m": 0.005, "body_qvel": 0.1, "wheel_qvel_mps": 0.1, "road_m": 0.01,
    "mass_estimate_kg": 15_000.0, "speed_mps": 10.0, "preview_left_m": 0.01,
    "preview_right_m": 0.01,
}

#: Reward weights used for training (the env's terms scaled up; metrics do not depend on
#: them): comfort and road holding weighted alike, travel a tenth.
DEFAULT_TRAIN_ENV_KWARGS: dict[str, Any] = {
    "comfort_weight": 30.0, "road_holding_weight": 30.0, "travel_weight": 3.0,
}


def obs_scale_for(layout: dict[str, slice]) -> np.ndarray:
    """The ``(dim,)`` divisor vector for an observation layout."""
    dim = max(s.stop for s in layout.values())
    out = np.ones(dim, np.float32)
    for name, sl in layout.items():
        out[sl] = OBS_SCALE[name]
    return out


class SB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` of ``num_envs`` buses: the native batch with same-step autoreset.

    Finished sub-envs are reset within the step (SB3's convention); their infos carry
    ``terminal_observation``, ``TimeLimit.truncated`` (a truncation, not a termination),
    ``episode`` (``{"r": return, "l": length}``) and ``mass_kg``.

    Args:
        num_envs: number of buses, >= 1.
        seed: first reset seed (sub-env ``i`` gets ``seed + i``); ``None``: fresh entropy.
        obs_scale: optional ``(obs_dim,)`` divisors applied to observations (a policy's
            fixed input normalisation; ``None``: SI observations).
        **kwargs: env keyword arguments (see
            :class:`~busuq.envs.bus_env.BusAirSuspensionEnv`).
    """

    def __init__(self, num_envs: int = 1, *, seed: int | None = None,
                 obs_scale: NDArray | None = None, **kwargs: Any) -> None:
        self.venv = BusAirSuspensionVectorEnv(num_envs, autoreset_mode="SameStep", **kwargs)
        n = self.venv.num_envs
        dim = self.venv.core.obs_dim
        self.scale = (np.ones(dim, np.float32) if obs_scale is None
                      else np.asarray(obs_scale, np.float32).reshape(dim))
        high = self.venv.single_observation_space.high / self.scale
        obs_space = spaces.Box(-high, high, dtype=np.float32)
        super().__init__(n, obs_space, self.venv.single_action_space)
        self._seed = seed
        self._actions: NDArray | None = None
        self._ret = np.zeros(n)
        self._len = np.zeros(n, dtype=np.int64)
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


def make_sb3_vec_env(num_envs: int = 1, *, seed: int | None = None,
                     obs_scale: NDArray | None = None, **kwargs: Any) -> SB3VecEnv:
    """An :class:`SB3VecEnv` of ``num_envs`` buses (same arguments)."""
    return SB3VecEnv(num_envs, seed=seed, obs_scale=obs_scale, **kwargs)


def _atomic_json(path: Path, obj: Any) -> None:
    write_json(path, nan_to_none(obj))  # strict JSON: a missing value as null


def _atomic_save(model: Any, path: Path) -> None:
    with atomic_path(path, suffix=".zip") as tmp:
        model.save(tmp)


def _save_for_si(model: Any, path: Path, scale: NDArray) -> None:
    """Save ``model`` with the observation scaling folded in (it takes SI observations);
    the training model itself is left exactly as it was."""
    from busuq.controllers.sb3 import fold_obs_scale

    state = {k: v.clone() for k, v in model.policy.state_dict().items()}
    space = model.observation_space
    fold_obs_scale(model, scale)
    try:
        _atomic_save(model, path)
    finally:
        model.policy.load_state_dict(state)
        model.observation_space = model.policy.observation_space = space


def train(*, algo: str = "sac", action_mode: str = "semi_active", timesteps: int = 200_000,
          out: str | Path, seed: int = 0, n_envs: int = 8,
          env_kwargs: dict[str, Any] | None = None, max_wall_s: float | None = None,
          checkpoint_every: int = 50_000, progress_bar: bool = True,
          hyperparams: dict[str, Any] | None = None, init_from: str | None = None,
          init_steps: int = 1000, init_epochs: int = 30,
          init_model: str | Path | None = None, resume: bool = False,
          overwrite: bool = False,
          log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train a policy and save it in ``out``.

    Args:
        algo: ``"sac"``, ``"ppo"`` or ``"td3"``.
        action_mode: the env's action mode.
        timesteps: total env steps (all buses together), >= 1.
        out: output folder; it must not hold another training run
            (:func:`busuq.run_folder.prepare_run_folder`) unless ``resume`` or
            ``overwrite``.
        seed: training seed >= 0 (env reset seeds ``seed * 1000 + i``, all below
            :data:`TRAIN_SEED_LIMIT`; torch).
        n_envs: buses in the vector env.
        env_kwargs: extra env keywords (default :data:`DEFAULT_TRAIN_ENV_KWARGS`).
        max_wall_s: stop after this wall time (s), whatever the step count.
        checkpoint_every: env steps between checkpoints.
        progress_bar: show SB3's progress bar (tqdm/rich).
        hyperparams: algorithm keyword overrides.
        init_from: a baseline controller name (e.g. ``"skyhook"``) to imitate before the
            RL training (behaviour cloning of the actor's mean, and for PPO a value fit on
            the discounted returns of the baseline's episodes); PPO only.
        init_steps: vector-env steps of baseline data for ``init_from``.
        init_epochs: passes over that data (Adam, mini-batches of 1,024).
        init_model: a saved SB3 model (``.zip``) of the same algorithm and network whose
            parameters start the training (fine-tuning, e.g. with other reward weights); a
            model that takes SI observations (its ``config.json`` beside it says
            ``obs_scale_folded``) is unfolded first.
        resume: continue the run in ``out`` from its latest checkpoint
            (``out/checkpoints/step_N.zip``) up to ``timesteps`` in total; the other
            arguments must describe the same run (the env and algorithm settings are
            taken from the checkpoint's model).
        overwrite: replace the run in ``out`` (its files are removed once the arguments
            are checked).
        log: callback for messages.

    Returns:
        The saved config (also ``out/config.json``).
    """
    check_choice("algo", algo, ALGOS)
    check_count("timesteps", timesteps)
    check_count("seed", seed, 0)
    check_count("n_envs", n_envs)
    if 1000 * seed + n_envs > TRAIN_SEED_LIMIT:
        raise ValueError(f"seed={seed!r} with n_envs={n_envs!r}: the reset seeds 1000 seed + i "
                         f"must stay below {TRAIN_SEED_LIMIT} (evaluation seeds lie above); "
                         f"allowed: 1000 seed + n_envs <= {TRAIN_SEED_LIMIT}")
    check_count("init_epochs", init_epochs)
    check_count("checkpoint_every", checkpoint_every)
    check_count("init_steps", init_steps)
    if sum(x is not None and x is not False for x in (init_from, init_model, resume)) > 1:
        raise ValueError("init_from, init_model and resume exclude each other")
    if max_wall_s is not None:
        check_number("max_wall_s", max_wall_s, "s", 0.0, float("inf"), lo_open=True)
    prepare_run_folder(out, resume=resume, overwrite=overwrite)
    resume_from = _latest_checkpoint(Path(out)) if resume else None
    if resume and resume_from is None:
        raise FileNotFoundError(f"resume: no checkpoint in {Path(out) / 'checkpoints'}")
    if init_model is not None and not Path(init_model).is_file():
        raise FileNotFoundError(f"init_model={str(init_model)!r}: no such model file")
    import torch
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback

    from busuq.envs.episode_reference import observation_layout
    from busuq.envs.settings import EnvSettings

    say = log or (lambda _m: None)
    torch.set_num_threads(1)
    out = Path(out)
    kw = dict(DEFAULT_TRAIN_ENV_KWARGS if env_kwargs is None else env_kwargs)
    kw["action_mode"] = action_mode
    settings = EnvSettings.from_kwargs(**kw)
    scale = obs_scale_for(observation_layout(settings.observe_full_state,
                                             settings.observe_mass, preview=settings.preview,
                                             preview_points=settings.preview_points))
    venv = make_sb3_vec_env(n_envs, seed=seed * 1000, obs_scale=scale, **kw)
    hp: dict[str, Any]
    if algo == "sac":
        hp = {"learning_rate": 1e-3, "buffer_size": 300_000, "batch_size": 256,
              "gamma": 0.98, "tau": 0.01, "train_freq": 1, "gradient_steps": 2,
              "learning_starts": 5_000, "policy_kwargs": {"net_arch": [128, 128]}}
        cls = SAC
    elif algo == "td3":
        hp = {"learning_rate": 1e-3, "buffer_size": 300_000, "batch_size": 256,
              "gamma": 0.98, "train_freq": 1, "gradient_steps": 2, "learning_starts": 5_000,
              "policy_kwargs": {"net_arch": [128, 128]}}
        cls = TD3
    else:
        hp = {"learning_rate": 3e-4, "n_steps": 256, "batch_size": 2048, "n_epochs": 5,
              "gamma": 0.98, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
              "policy_kwargs": {"net_arch": [128, 128], "log_std_init": -1.0}}
        cls = PPO
    hp.update(hyperparams or {})
    pk = dict(hp.get("policy_kwargs", {}))
    if isinstance(pk.get("activation_fn"), str):  # JSON-able name -> torch class
        acts = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh, "elu": torch.nn.ELU}
        name = pk["activation_fn"].lower()
        if name not in acts:
            raise ValueError(f"policy_kwargs.activation_fn={name!r} is not one of "
                             f"{sorted(acts)}")
        pk["activation_fn"] = acts[name]
        hp["policy_kwargs"] = pk
    if algo == "ppo":  # mini-batches that divide the rollout
        hp["batch_size"] = min(hp["batch_size"], hp["n_steps"] * n_envs)
    model = cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hp)
    done_before = 0
    if resume_from is not None:
        model = cls.load(resume_from[1], env=venv, device="cpu")
        done_before = int(model.num_timesteps)
        say(f"resuming from {resume_from[1]} ({done_before} steps)")
    elif init_model is not None:
        try:
            model.set_parameters(str(init_model), exact_match=True, device="cpu")
        except (RuntimeError, ValueError, KeyError) as exc:
            first = "; ".join(str(exc).split("\n\t")[:2])  # torch lists every tensor
            raise ValueError(f"init_model={str(init_model)!r} does not fit a {algo} model "
                             f"with these hyper-parameters: {first}") from exc
        if _takes_si(Path(init_model)):  # back to the scaled observations it trains on
            from busuq.controllers.sb3 import fold_obs_scale

            fold_obs_scale(model, scale, inverse=True)
            model.observation_space = model.policy.observation_space = venv.observation_space
    if overwrite:
        removed = clear_run_folder(out)
        if removed:
            say(f"overwriting the run in {out} ({', '.join(removed)})")
    init_report = None
    if init_from is not None:
        if algo != "ppo":
            raise ValueError(f"init_from={init_from!r} is supported for algo='ppo' only")
        init_report = _imitate(model, venv, init_from, init_steps, hp["gamma"], say,
                               epochs=init_epochs)
    log_path = out / "progress.csv"
    t0 = time.time()

    rows: list[tuple] = []
    if resume_from is not None and log_path.exists():
        with io.StringIO(read_text(log_path), newline="") as fh:
            rows = [tuple(r) for r in list(csv.reader(fh))[1:]
                    if r and int(r[0]) <= done_before]

    class _Cb(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_ckpt = (done_before // checkpoint_every + 1) * checkpoint_every
            self.rows: list[tuple] = rows
            self.recent: list[float] = []

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.recent.append(info["episode"]["r"])
            if self.num_timesteps >= self.next_ckpt:
                self.next_ckpt += checkpoint_every
                r = float(np.mean(self.recent[-50:])) if self.recent else float("nan")
                self.rows.append((self.num_timesteps, round(time.time() - t0, 1), r))
                with interrupts_deferred():  # the checkpoint's files, all of them or none
                    _atomic_save(self.model,
                                 out / "checkpoints" / f"step_{self.num_timesteps}.zip")
                    with atomic_open(log_path, newline="") as fh:
                        w = csv.writer(fh)
                        w.writerow(["timesteps", "wall_s", "mean_return_last50"])
                        w.writerows(self.rows)
                    _save_for_si(self.model, out / "model.zip", scale)
                    _atomic_json(out / "config.json",
                                 make_config(int(self.num_timesteps), complete=False))
                elapsed = time.time() - t0
                done = self.num_timesteps - done_before
                left = elapsed / max(done, 1) * max(timesteps - self.num_timesteps, 0)
                say(f"step {self.num_timesteps} of {timesteps}: mean return {r:.2f} "
                    f"({elapsed:.0f} s, about {left:.0f} s to go)")
            return max_wall_s is None or time.time() - t0 < max_wall_s

    hp_json = json.loads(json.dumps(hp, default=str))

    def make_config(steps: int, complete: bool) -> dict[str, Any]:
        return {
            "format": "busuq.policy", "version": 1, "algo": algo, "action_mode": action_mode,
            "env_id": "BusAirSuspension-v0", "env_kwargs": settings.to_kwargs(),
            "n_envs": n_envs, "seed": seed, "reset_seed_base": seed * 1000,
            "timesteps_requested": timesteps, "timesteps_done": steps,
            "complete": complete,
            "wall_s": round(time.time() - t0, 1), "max_wall_s": max_wall_s,
            "hyperparams": hp_json, "obs_scale": scale.tolist(), "obs_scale_folded": True,
            "torch_threads": 1,
            "init_from": init_from, "init_steps": init_steps if init_from else 0,
            "init_epochs": init_epochs if init_from else 0,
            "init_report": init_report,
            "init_model": None if init_model is None else str(init_model),
            "resumed_from_step": None if resume_from is None else resume_from[0],
            "sb3_version": __import__("stable_baselines3").__version__,
        }

    cb = _Cb()
    say(f"training: {algo} on {n_envs} buses, {timesteps} steps in total, into {out}")
    with warnings.catch_warnings():  # SB3's bar is tqdm.rich, which calls itself alpha
        warnings.filterwarnings("ignore", message="rich is experimental")
        model.learn(total_timesteps=max(timesteps - done_before, 0), callback=cb,
                    progress_bar=progress_bar, reset_num_timesteps=resume_from is None)
    # a run ends at its step count or at max_wall_s (the limit it was given): complete
    config = nan_to_none(make_config(int(model.num_timesteps), complete=True))
    with interrupts_deferred():
        _save_for_si(model, out / "model.zip", scale)
        _atomic_json(out / "config.json", config)
    venv.close()
    return config


def _takes_si(model_zip: Path) -> bool:
    """Whether a saved model takes SI observations (its config beside it says so)."""
    cfg = model_zip.with_name("config.json")
    if not cfg.is_file():
        return False
    try:
        config = read_json(cfg)
    except ValueError:
        return False
    return isinstance(config, dict) and bool(config.get("obs_scale_folded"))


def _latest_checkpoint(out: Path) -> tuple[int, Path] | None:
    """``(N, out/checkpoints/step_N.zip)`` with the largest ``N``, or None."""
    found = []
    for f in (out / "checkpoints").glob("step_*.zip"):
        tail = f.stem[len("step_"):]
        if tail.isdigit():
            found.append((int(tail), f))
    return max(found) if found else None


def _imitate(model: Any, venv: Any, baseline: str, steps: int, gamma: float,
             say: Callable[[str], None], epochs: int = 30) -> dict[str, float]:
    """Fit a PPO policy's action mean to a baseline and its value to the returns.

    Runs the baseline for ``steps`` vector steps in ``venv`` (the SB3 adapter, scaled
    observations), then minimises the mean squared error of the deterministic action and
    of the value (discounted returns of the baseline's trajectories) with Adam.
    """
    import torch

    from busuq.controllers import make_controller

    native = venv.venv
    ctrl = make_controller(baseline, native)
    obs = venv.reset()
    n = venv.num_envs
    xs, ys, rs, dones = [], [], [], []
    for _ in range(steps):
        act, _ = ctrl.predict(obs * venv.scale)
        xs.append(obs.copy())
        ys.append(act.copy())
        obs, rew, done, _ = venv.step(act)
        rs.append(rew.copy())
        dones.append(done.copy())
    # discounted returns, backwards (an episode end cuts the sum)
    ret = np.zeros((steps, n), np.float32)
    g = np.zeros(n, np.float32)
    for k in range(steps - 1, -1, -1):
        g = rs[k] + gamma * g * (1.0 - dones[k])
        ret[k] = g
    x = torch.as_tensor(np.concatenate(xs), dtype=torch.float32)
    y = torch.as_tensor(np.concatenate(ys), dtype=torch.float32)
    v = torch.as_tensor(ret.reshape(-1), dtype=torch.float32)
    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=2e-3)
    gen = torch.Generator().manual_seed(0)
    m = x.shape[0]
    for epoch in range(epochs):
        perm = torch.randperm(m, generator=gen)
        tot_a = tot_v = 0.0
        for i in range(0, m, 1024):
            idx = perm[i:i + 1024]
            feats = pol.extract_features(x[idx])
            lat_pi, lat_vf = pol.mlp_extractor(feats)
            mean = pol.action_net(lat_pi)
            value = pol.value_net(lat_vf).squeeze(-1)
            loss_a = torch.mean((mean - y[idx]) ** 2)
            loss_v = torch.mean((value - v[idx]) ** 2) / (1.0 + float(v.var()))
            opt.zero_grad()
            (loss_a + loss_v).backward()
            opt.step()
            tot_a += float(loss_a.detach()) * len(idx)
            tot_v += float(loss_v.detach()) * len(idx)
        if epoch % 5 == 4 or epoch == epochs - 1:
            say(f"imitation of {baseline} epoch {epoch + 1}: action mse {tot_a / m:.4f}, "
                f"value loss {tot_v / m:.4f}")
    venv.reset()
    return {"action_mse": tot_a / m, "value_loss": tot_v / m, "samples": int(m)}
