"""The training recipes of the shipped learned policies, and their mass-study variants.

Each recipe of :data:`RECIPES` is one :func:`busuq.distillation.distill` run: the teacher
(a privileged model-based controller and its options), the student's env (action mode, road
preview), its features, its network and the DAgger settings. ``busuq train --recipe NAME
--seed S --out DIR`` runs it (:func:`train_recipe`); the shipped policies in
``busuq.assets/policies/NAME`` are its runs with seeds 0, 1, 2.

The mass-robustness study trains each recipe under other load assumptions
(:data:`MASS_VARIANTS`): ``nominal`` (every episode at the nominal 15,742 kg), ``ass1``
(the assumed distribution Ass1), ``real`` (the measured fleet, truncated to the bus's
range: the shipped policies) and ``estimate`` (the measured fleet with the mass estimate
in the student's observation, with the DNN estimator's error, 190 kg std).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

from busuq.controllers.scheduling import ESTIMATED_MASS_NOISE_STD_KG, NOMINAL_MASS_KG
from busuq.learned import FeatureSpec
from busuq.utils.validation import check_choice

__all__ = ["AS_BUILT_RANDOMISE", "CAMERA", "MASS_VARIANTS", "NOMINAL_MASS_KG", "RECIPES",
           "recipe_arguments", "train_recipe"]


_DAGGER = {"n_envs": 64, "iterations": 12, "beta_decay": 0.6, "stride": 2,
           "fit_steps": 800, "batch_size": 1024, "learning_rate": 1e-3,
           "final_learning_rate": 1e-4, "buffer_samples": 1_000_000, "heldout_episodes": 16,
           "hidden": (256, 256)}
_TRAIN_ENV = {"episode_duration_s": 4.0, "mass_dist": "real"}
#: The road preview of the preview policies: a 6 m look-ahead, 10 points per track.
PREVIEW = {"preview": "lookahead", "preview_distance_m": 6.0, "preview_points": 10}
_SENSORS = FeatureSpec(sensor_history=4, action_history=2, mass_observer=True)
_ROAD = FeatureSpec(sensor_history=4, action_history=2, mass_observer=True, road_points=21,
                    road_step_s=0.02)

#: name -> the arguments of :func:`busuq.distillation.distill` (without ``out`` / ``seed``).
#: The teachers are the best privileged controllers of each mode, designed at the
#: episode's exact mass (``design_mass="true"``).
RECIPES: dict[str, dict[str, Any]] = {
    "semi_active": {
        "teacher": "mpc_semi_active",
        "teacher_options": {"preview": "none", "design_mass": "true"},
        "env_kwargs": {"action_mode": "semi_active", **_TRAIN_ENV},
        "features": _SENSORS, **_DAGGER, "iterations": 16, "fit_steps": 1000,
    },
    "semi_active_preview": {
        "teacher": "mpc_semi_active",
        "teacher_options": {"preview": "lookahead", "design_mass": "true"},
        "env_kwargs": {"action_mode": "semi_active", **PREVIEW, **_TRAIN_ENV},
        "features": _ROAD, **_DAGGER, "iterations": 16, "fit_steps": 1000,
    },
    "active": {
        "teacher": "mpc_active",
        "teacher_options": {"preview": "none", "design_mass": "true", "q_tyre": 1.2,
                            "q_tyre_mass_exponent": 3.0},
        "env_kwargs": {"action_mode": "active", **_TRAIN_ENV},
        "features": _SENSORS, **_DAGGER,
    },
    "active_preview": {
        "teacher": "mpc_active",
        "teacher_options": {"preview": "lookahead", "design_mass": "true",
                            "q_tyre_mass_exponent": 3.0},
        "env_kwargs": {"action_mode": "active", **PREVIEW, **_TRAIN_ENV},
        "features": _ROAD, **_DAGGER,
    },
}

#: The bus as built (``realism="as_built"``, docs/env.md "The bus as built"): the training
#: episodes' realism arguments are drawn around the profile's values, per group of 16
#: buses and DAgger iteration (:func:`busuq.distillation.draw_realism`), so that one
#: policy holds over a band: the actuator's lag (0.75-1.25 times the profile's), its delay
#: (semi-active: none in three of four draws, one period in the fourth; active: 0, 1, 1
#: or 2 periods), each sensor's noise (0.75-1.5 times) and the camera's noise (0.75-1.5
#: times) and latency (40-60 ms). The teachers (privileged) are designed for each group's
#: bus and read its actuators and the true road ahead from the full state. (On tuning
#: seeds 100-163 the active student without randomisation lost 8.5 and 20 points of W_k
#: with no delay or two periods; with it 1-4; a band of 0.5-1.5 times the lag and 0.5-2
#: times the noise cost 0.8 points more at the profile's values than this one.)
AS_BUILT_NOISE = {"accel_noise_std_mps2": [0.0225, 0.045],
                  "wheel_accel_noise_std_mps2": [0.075, 0.15],
                  "deflection_noise_std_m": [0.000375, 0.00075]}
AS_BUILT_RANDOMISE: dict[str, dict[str, Any]] = {
    "semi_active": {"actuator_time_constant_s": [0.01125, 0.01875],
                    "actuator_delay_steps": [0, 0, 0, 1], **AS_BUILT_NOISE},
    "active": {"actuator_time_constant_s": [0.015, 0.025],
               "actuator_delay_steps": [0, 1, 1, 2], **AS_BUILT_NOISE},
}
#: The camera's randomised settings (preview recipes as built).
AS_BUILT_CAMERA_RANDOMISE = {"preview_noise_std_m": [0.00225, 0.0045],
                             "preview_latency_s": [0.04, 0.06]}
#: The preview of the as-built preview policies: the profile's camera (4.5-15 m, 10
#: points per track), trained from 3 m/s (a city bus's slow driving) to 20 m/s.
CAMERA = {"preview": "lookahead", "preview_points": 10, "speed_range_mps": (3.0, 20.0)}
_AS_BUILT_ENV = {"realism": "as_built", **_TRAIN_ENV}
#: the as-built students' features: the Kalman filter's estimate (noisy sensors) and three
#: past actions (a delay of up to two periods); semi-active eight sensor frames
_AS_BUILT_SENSORS = FeatureSpec(sensor_history=4, action_history=3, mass_observer=True,
                                state_observer=True)
_AS_BUILT_SEMI = FeatureSpec(sensor_history=8, action_history=3, mass_observer=True,
                             state_observer=True)
_AS_BUILT_ROAD = FeatureSpec(sensor_history=8, action_history=3, mass_observer=True,
                             state_observer=True, road_points=41, road_step_s=0.025,
                             road_map=True)

RECIPES.update({
    "semi_active_as_built": {
        "teacher": "mpc_semi_active",
        "teacher_options": {"preview": "none", "design_mass": "true", "r_force": 0.02},
        "env_kwargs": {"action_mode": "semi_active", **_AS_BUILT_ENV},
        "features": _AS_BUILT_SEMI, **_DAGGER, "iterations": 16, "fit_steps": 1000,
        "randomise": AS_BUILT_RANDOMISE["semi_active"], "randomise_groups": 4,
    },
    "semi_active_preview_as_built": {
        "teacher": "mpc_semi_active",
        "teacher_options": {"preview": "lookahead", "design_mass": "true", "r_force": 0.05},
        "env_kwargs": {"action_mode": "semi_active", **CAMERA, **_AS_BUILT_ENV},
        "features": _AS_BUILT_ROAD, **_DAGGER, "iterations": 16, "fit_steps": 1000,
        "randomise": {**AS_BUILT_RANDOMISE["semi_active"], **AS_BUILT_CAMERA_RANDOMISE},
        "randomise_groups": 4,
    },
    "active_as_built": {
        # q_tyre 1.0 (the ideal recipe's 1.2 gave -47.4 % W_k at -4.2 % wheel load on the
        # tuning seeds, 1.0 -48.5 % at -2.3 %: the ideal policy's wheel load)
        "teacher": "mpc_active",
        "teacher_options": {"preview": "none", "design_mass": "true", "q_tyre": 1.0,
                            "q_tyre_mass_exponent": 3.0},
        "env_kwargs": {"action_mode": "active", **_AS_BUILT_ENV},
        "features": _AS_BUILT_SENSORS, **_DAGGER,
        "randomise": AS_BUILT_RANDOMISE["active"], "randomise_groups": 4,
    },
    "active_preview_as_built": {
        "teacher": "mpc_active",
        "teacher_options": {"preview": "lookahead", "design_mass": "true",
                            "q_tyre_mass_exponent": 3.0},
        "env_kwargs": {"action_mode": "active", **CAMERA, **_AS_BUILT_ENV},
        "features": _AS_BUILT_ROAD, **_DAGGER,
        "randomise": {**AS_BUILT_RANDOMISE["active"], **AS_BUILT_CAMERA_RANDOMISE},
        "randomise_groups": 4,
    },
})

#: Load assumption -> env keywords of the training episodes (and the student's inputs).
MASS_VARIANTS: dict[str, dict[str, Any]] = {
    "nominal": {"mass_dist": NOMINAL_MASS_KG},
    "ass1": {"mass_dist": "ass1"},
    "real": {"mass_dist": "real"},
    "estimate": {"mass_dist": "real", "observe_mass": True,
                 "mass_noise_std_kg": ESTIMATED_MASS_NOISE_STD_KG},
}


def recipe_arguments(name: str, mass_variant: str = "real") -> dict[str, Any]:
    """The :func:`~busuq.distillation.distill` arguments of recipe ``name`` under a load
    assumption of :data:`MASS_VARIANTS` (a deep copy)."""
    check_choice("recipe", name, tuple(RECIPES))
    check_choice("mass_variant", mass_variant, tuple(MASS_VARIANTS))
    args = copy.deepcopy(RECIPES[name])
    args["env_kwargs"].update(MASS_VARIANTS[mass_variant])
    if mass_variant == "estimate":
        spec: FeatureSpec = args["features"]
        args["features"] = FeatureSpec(**{**spec.__dict__, "mass_estimate": True})
    return args


def train_recipe(name: str, *, out: str | Path, seed: int = 0, mass_variant: str = "real",
                 resume: bool = False, overwrite: bool = False,
                 max_wall_s: float | None = None,
                 log: Callable[[str], None] | None = None, rollout_groups: int = 1,
                 workers: int | None = None, scheduler: str | None = None,
                 client: Any = None, **overrides: Any) -> dict[str, Any]:
    """Train recipe ``name`` (:data:`RECIPES`) with training seed ``seed`` into ``out``.

    ``overrides`` replace recipe arguments (e.g. ``iterations`` for a short run, or with
    ``resume`` to end a run at the iterations it has done); ``max_wall_s`` stops after the
    iteration that passes it (an incomplete run, resumable); ``overwrite`` replaces a run
    in ``out``; ``rollout_groups`` and ``workers`` / ``scheduler`` / ``client`` run the
    rollouts in groups, on Dask (:func:`busuq.distillation.distill`). Returns the saved
    policy's config.
    """
    from busuq.distillation import distill

    args = recipe_arguments(name, mass_variant)
    unknown = sorted(set(overrides) - set(args))
    if unknown:
        raise ValueError(f"unknown recipe argument(s) {unknown}; allowed: {sorted(args)}")
    args.update(overrides)
    return distill(out=out, seed=seed, resume=resume, overwrite=overwrite,
                   max_wall_s=max_wall_s, log=log,
                   tags={"recipe": name, "mass_variant": mass_variant},
                   rollout_groups=rollout_groups, workers=workers, scheduler=scheduler,
                   client=client, **args)
