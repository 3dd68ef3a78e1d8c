"""Build the native air-spring callback against the installed MuJoCo's headers.

Everything else is configured in pyproject.toml. MuJoCo must be importable at build time
(it is a build requirement) and must be the same version at run time: busuq checks
``mjVERSION_HEADER`` against ``mujoco.mj_version()`` when it loads the library.
"""

import os

from setuptools import Extension, setup


def _mujoco_include() -> str:
    import mujoco

    inc = os.path.join(os.path.dirname(mujoco.__file__), "include")
    if not os.path.exists(os.path.join(inc, "mujoco", "mujoco.h")):
        raise RuntimeError(f"MuJoCo headers not found under {inc}")
    return inc


setup(
    ext_modules=[
        Extension(
            "busuq.envs._airspring",
            sources=["envs/_airspring.c", "envs/_episode.c"],
            include_dirs=[_mujoco_include()],
            extra_compile_args=["-O2"],
            libraries=["m"],
        )
    ]
)
