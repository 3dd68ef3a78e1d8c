"""``busuq train``: train a suspension controller on the native vector env.

``--recipe NAME`` trains a shipped learned policy's recipe (:data:`busuq.recipes.RECIPES`:
DAgger distillation of a privileged controller into a sensor policy); otherwise SB3
(``--algo sac|ppo|td3``). ``--out`` must not hold another training run unless ``--resume``
continues it or ``--overwrite`` replaces it. Ctrl-C stops a run with one line (exit code
130); the last checkpoint is kept and ``--resume`` continues from it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from busuq.commands._common import (
    add_dask_arguments,
    dask_options,
    emit_json,
    json_object,
    positive,
)
from busuq.utils.validation import check_count

#: the SB3 flags' defaults (``--recipe`` refuses a flag that differs from them)
_SB3_DEFAULTS: dict[str, object] = {
    "algo": "sac", "action_mode": "semi_active", "timesteps": 200_000, "n_envs": 8,
    "mass_dist": "real", "checkpoint_every": 50_000, "env_kwargs": None, "init_from": None,
    "init_steps": 1000, "init_epochs": 30, "init_model": None, "hyperparams": None,
    "no_progress": False,
}


def _given(args: argparse.Namespace, defaults: dict[str, object]) -> list[str]:
    """The flags of ``defaults`` that ``args`` sets to another value."""
    return ["--" + k.replace("_", "-") for k, v in defaults.items() if getattr(args, k) != v]


def register(sub: argparse._SubParsersAction) -> None:
    from busuq.recipes import MASS_VARIANTS, RECIPES

    p = sub.add_parser("train", help="train a controller (a shipped recipe, or SAC/PPO/TD3) "
                       "on BusAirSuspension-v0", description=__doc__)
    p.add_argument("--recipe", choices=sorted(RECIPES), default=None,
                   help="train a shipped learned policy's recipe (DAgger distillation); "
                        "uses --out, --seed, --mass-variant, --iterations, --max-wall-s, "
                        "--resume, --overwrite, --json")
    p.add_argument("--mass-variant", choices=sorted(MASS_VARIANTS), default="real",
                   help="--recipe: the training load assumption (default real: the measured "
                        "fleet; nominal, ass1, estimate: with the mass estimate observed)")
    p.add_argument("--iterations", type=int, default=None,
                   help="--recipe: DAgger iterations (default: the recipe's; with --resume "
                        "any number from the iterations done: the run ends there)")
    p.add_argument("--rollout-groups", type=int, default=None,
                   help="--recipe: run each iteration's episodes as this many groups of "
                        "buses, one task each (default 1: one vector env; a training "
                        "argument: other groups, other numbers)")
    add_dask_arguments(p, "--recipe's rollout groups (the numbers of the serial run with the "
                          "same --rollout-groups)")
    p.add_argument("--algo", choices=("sac", "ppo", "td3"), default=_SB3_DEFAULTS["algo"],
                   help="SB3 algorithm (default sac)")
    p.add_argument("--action-mode", choices=("semi_active", "active"),
                   default=_SB3_DEFAULTS["action_mode"],
                   help="env action mode (default semi_active)")
    p.add_argument("--timesteps", type=int, default=_SB3_DEFAULTS["timesteps"],
                   help="total env steps, all buses together (default 200,000)")
    p.add_argument("--out", required=True, help="output folder (model.zip, config.json, ...)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument("--n-envs", type=int, default=_SB3_DEFAULTS["n_envs"],
                   help="buses in the vector env (default 8)")
    p.add_argument("--mass-dist", default=_SB3_DEFAULTS["mass_dist"],
                   help="mass distribution: real, ass1, ass2, a file or a mass in kg")
    p.add_argument("--max-wall-s", type=float, default=None,
                   help="stop after this wall time, s (default: no limit); --recipe: after "
                        "the iteration that passes it, an incomplete run that --resume "
                        "continues (evaluate it as it is with evaluate --allow-incomplete)")
    p.add_argument("--checkpoint-every", type=int, default=_SB3_DEFAULTS["checkpoint_every"],
                   help="env steps between checkpoints (default 50,000)")
    p.add_argument("--env-kwargs", default=None,
                   help="JSON object of further env keyword arguments")
    p.add_argument("--init-from", default=None,
                   help="PPO: imitate this baseline first (e.g. skyhook), then train")
    p.add_argument("--init-steps", type=int, default=_SB3_DEFAULTS["init_steps"],
                   help="vector steps of baseline data for --init-from (default 1000)")
    p.add_argument("--init-epochs", type=int, default=_SB3_DEFAULTS["init_epochs"],
                   help="passes over the baseline data for --init-from (default 30)")
    p.add_argument("--init-model", default=None,
                   help="start from this saved model's parameters (.zip of the same "
                        "algorithm and network): fine-tuning")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its latest checkpoint up to "
                        "--timesteps (--recipe: --iterations) in total")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the training run in --out (its config.json, model, "
                        "progress.csv and checkpoints/) instead of refusing the folder")
    p.add_argument("--hyperparams", default=None,
                   help="JSON object of algorithm keyword overrides")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the saved config as JSON")
    p.set_defaults(func=run)


def _mass_dist(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        return text


def _check_out(args: argparse.Namespace) -> None:
    """``--out`` may take the run: a writable folder without another run, or the run that
    ``--resume`` continues / ``--overwrite`` replaces (checked before any work)."""
    from busuq.run_folder import prepare_run_folder

    prepare_run_folder(args.out, resume=args.resume, overwrite=args.overwrite,
                       names={"out": "--out", "resume": "--resume",
                              "overwrite": "--overwrite"})


def _interrupted(out: str) -> KeyboardInterrupt:
    """The one line a Ctrl-C ends a training with (:func:`busuq.cli.main`: exit 130)."""
    ckpt = Path(out) / "checkpoints"
    if ckpt.is_dir() and any(ckpt.iterdir()):
        return KeyboardInterrupt(f"the last checkpoint is kept in {ckpt}; continue with the "
                                 f"same command and --resume")
    return KeyboardInterrupt(f"no checkpoint was written yet ({out}); start again")


def run(args: argparse.Namespace) -> int:
    if args.recipe is not None:
        given = _given(args, _SB3_DEFAULTS)
        if given:
            raise ValueError(f"{', '.join(given)} are SB3 options; --recipe trains with the "
                             f"recipe's own settings (it takes --out, --seed, --mass-variant, "
                             f"--iterations, --max-wall-s, --resume, --rollout-groups, "
                             f"--workers, --scheduler, --json)")
        return _run_recipe(args)
    given = _given(args, {"mass_variant": "real", "iterations": None,
                          "rollout_groups": None, "workers": None, "scheduler": None})
    if given:
        raise ValueError(f"{', '.join(given)} need --recipe")
    from busuq.training import DEFAULT_TRAIN_ENV_KWARGS, train

    check_count("--timesteps", args.timesteps)
    check_count("--n-envs", args.n_envs)
    check_count("--checkpoint-every", args.checkpoint_every)
    if args.max_wall_s is not None:
        positive("--max-wall-s", args.max_wall_s, "s")
    kw = dict(DEFAULT_TRAIN_ENV_KWARGS)
    if args.env_kwargs:
        kw.update(json_object("--env-kwargs", args.env_kwargs))
    kw["mass_dist"] = _mass_dist(args.mass_dist)
    hp = json_object("--hyperparams", args.hyperparams) if args.hyperparams else None
    if args.init_from is not None:
        from busuq.controllers import BASELINES

        if args.init_from not in BASELINES:
            raise ValueError(f"--init-from={args.init_from!r} is not one of {sorted(BASELINES)}")
        if args.algo != "ppo":
            raise ValueError("--init-from needs --algo ppo")
    # validate the env arguments and the output folder before any work
    from busuq.envs.settings import EnvSettings

    EnvSettings.from_kwargs(**{**kw, "action_mode": args.action_mode})
    _check_out(args)
    quiet = args.json
    try:
        config = train(algo=args.algo, action_mode=args.action_mode,
                       timesteps=args.timesteps, out=args.out, seed=args.seed,
                       n_envs=args.n_envs, env_kwargs=kw, max_wall_s=args.max_wall_s,
                       checkpoint_every=args.checkpoint_every,
                       progress_bar=not (args.no_progress or quiet), hyperparams=hp,
                       init_from=args.init_from, init_steps=args.init_steps,
                       init_epochs=args.init_epochs, init_model=args.init_model,
                       resume=args.resume, overwrite=args.overwrite,
                       log=None if quiet else print)
    except KeyboardInterrupt:
        raise _interrupted(args.out) from None
    if args.json:
        emit_json(config)
    else:
        print(f"saved {args.out}/model.zip ({config['timesteps_done']} steps, "
              f"{config['wall_s']:.0f} s)")
    return 0


def _run_recipe(args: argparse.Namespace) -> int:
    from busuq.distillation import MAX_SEED
    from busuq.recipes import train_recipe

    check_count("--seed", args.seed, 0, MAX_SEED)
    over = {}
    if args.iterations is not None:
        over["iterations"] = check_count("--iterations", args.iterations, 1, 99)
    if args.max_wall_s is not None:
        positive("--max-wall-s", args.max_wall_s, "s")
    groups = 1 if args.rollout_groups is None else check_count("--rollout-groups",
                                                               args.rollout_groups, 1, 1000)
    dask = dask_options(args)
    _check_out(args)
    quiet = args.json
    try:
        config = train_recipe(args.recipe, out=args.out, seed=args.seed,
                              mass_variant=args.mass_variant, resume=args.resume,
                              overwrite=args.overwrite, max_wall_s=args.max_wall_s,
                              log=None if quiet else print, rollout_groups=groups,
                              **dask, **over)
    except KeyboardInterrupt:
        raise _interrupted(args.out) from None
    if args.json:
        emit_json(config)
        return 0
    tr = config["training"]
    state = ("" if tr["complete"] else
             f", incomplete: {tr['iterations_done']} of {tr['iterations']} iterations; "
             f"continue it with --resume")
    print(f"saved {args.out}/policy.pt ({tr['wall_s']:.0f} s{state})")
    return 0
