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

from busuq.learned import FeatureSpec
from busuq.validation import check_choice

__all__ = ["MASS_VARIANTS", "NOMINAL_MASS_KG", "RECIPES", "recipe_arguments", "train_recipe"]

#: Nominal mass, kg (the mean of the measured fleet distribution).
NOMINAL_MASS_KG = 15_742.0
#: Std of the mass estimate's error, kg (the DNN estimator's stop-segment error).
ESTIMATE_NOISE_STD_KG = 190.0

_DAGGER = {"n_envs": 64, "iterations": 10, "beta_decay": 0.5, "stride": 2,
           "fit_steps": 400, "batch_size": 1024, "learning_rate": 1e-3,
           "final_learning_rate": 1e-4, "buffer_samples": 1_000_000, "heldout_episodes": 16,
           "hidden": (128, 128)}
_TRAIN_ENV = {"episode_duration_s": 4.0, "mass_dist": "real"}
_PREVIEW = {"preview": "lookahead", "preview_distance_m": 6.0, "preview_points": 10}

#: name -> the arguments of :func:`busuq.distillation.distill` (without ``out`` / ``seed``).
RECIPES: dict[str, dict[str, Any]] = {
    "active": {
        "teacher": "lqr", "teacher_options": {},
        "env_kwargs": {"action_mode": "active", **_TRAIN_ENV},
        "features": FeatureSpec(sensor_history=4, action_history=2, mass_observer=True),
        **_DAGGER,
    },
}

#: Load assumption -> env keywords of the training episodes (and the student's inputs).
MASS_VARIANTS: dict[str, dict[str, Any]] = {
    "nominal": {"mass_dist": NOMINAL_MASS_KG},
    "ass1": {"mass_dist": "ass1"},
    "real": {"mass_dist": "real"},
    "estimate": {"mass_dist": "real", "observe_mass": True,
                 "mass_noise_std_kg": ESTIMATE_NOISE_STD_KG},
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
                 resume: bool = False, log: Callable[[str], None] | None = None,
                 **overrides: Any) -> dict[str, Any]:
    """Train recipe ``name`` (:data:`RECIPES`) with training seed ``seed`` into ``out``.

    ``overrides`` replace recipe arguments (e.g. ``iterations`` for a short run).
    Returns the saved policy's config.
    """
    from busuq.distillation import distill

    args = recipe_arguments(name, mass_variant)
    unknown = sorted(set(overrides) - set(args))
    if unknown:
        raise ValueError(f"unknown recipe argument(s) {unknown}; allowed: {sorted(args)}")
    args.update(overrides)
    return distill(out=out, seed=seed, resume=resume, log=log,
                   tags={"recipe": name, "mass_variant": mass_variant}, **args)
