"""Package discovery under the folder mapping, and the two native extensions.

Everything else is configured in pyproject.toml. The root folders install under one namespace
(``[tool.setuptools] package-dir`` there: ``envs/`` -> ``busuq.envs``, ``uq/`` -> ``busuq.uq``,
``estimation/`` -> ``busuq.estimation``, ``assets/`` -> ``busuq.assets``), so nothing installs
as a bare ``envs`` or ``uq``. setuptools' own ``packages.find`` names packages after their
folders, which would install ``envs``; :func:`discover_packages` runs setuptools' namespace
discovery inside each mapped folder and prefixes what it finds with the mapped name, so a new
sub-package (such as ``busuq.commands``) or a new asset folder ships without editing a list.

MuJoCo must be importable at build time (it is a build requirement) and must be the same
version at run time: busuq checks ``mjVERSION_HEADER`` against ``mujoco.mj_version()`` when it
loads the library.
"""

import os
import tomllib

from setuptools import Extension, find_namespace_packages, setup

HERE = os.path.dirname(os.path.abspath(__file__))


def package_dir() -> dict[str, str]:
    """The ``package-dir`` mapping of pyproject.toml (installed name -> folder)."""
    with open(os.path.join(HERE, "pyproject.toml"), "rb") as fh:
        return dict(tomllib.load(fh)["tool"]["setuptools"]["package-dir"])


def discover_packages(mapping: dict[str, str]) -> list[str]:
    """Every package below each mapped folder, named under its installed name.

    A folder is a package when its name is an identifier (namespace discovery, so the asset
    folders without ``__init__.py`` are packages too and their files are package data);
    ``__pycache__`` is skipped.
    """
    found: set[str] = set()
    for name, folder in mapping.items():
        found.add(name)
        for sub in find_namespace_packages(where=os.path.join(HERE, folder),
                                           exclude=["__pycache__", "*.__pycache__"]):
            found.add(f"{name}.{sub}")
    return sorted(found)


def _mujoco_include() -> str:
    import mujoco

    inc = os.path.join(os.path.dirname(mujoco.__file__), "include")
    if not os.path.exists(os.path.join(inc, "mujoco", "mujoco.h")):
        raise RuntimeError(f"MuJoCo headers not found under {inc}")
    return inc


setup(
    packages=discover_packages(package_dir()),
    ext_modules=[
        # the air-spring force law, the reservoir dynamics and a zero clock (MuJoCo callbacks)
        Extension("busuq.envs._airspring", sources=["envs/_airspring.c"],
                  include_dirs=[_mujoco_include()], extra_compile_args=["-O2"],
                  libraries=["m"]),
        # the env's per-step episode arithmetic (busuq.envs.episode_native)
        Extension("busuq.envs._episode", sources=["envs/_episode.c"],
                  include_dirs=[_mujoco_include()], extra_compile_args=["-O2"],
                  libraries=["m"]),
    ],
)
