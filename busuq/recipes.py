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

__all__ = ["MASS_VARIANTS", "NOMINAL_MASS_KG", "RECIPES", "recipe_arguments", "train_recipe"]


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
