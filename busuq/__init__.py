"""busuq: city-bus air-suspension design under load uncertainty.

Subpackages (installed from the repository root folders):

- :mod:`busuq.envs` — bus parameters, the 7-DOF MuJoCo model, roads, the Gymnasium env.
- :mod:`busuq.uq` — distributions, sampling, Monte Carlo / QMC / polynomial chaos, statistics.
- :mod:`busuq.estimation` — mass identification from CAN / telematics logs.
- :mod:`busuq.assets` — shipped presets, MJCF, distributions and trained models.

This top-level module stays import-light; the command line lives in :mod:`busuq.cli`.
"""

__version__ = "0.1.0"
