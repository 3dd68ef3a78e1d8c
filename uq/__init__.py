"""busuq.uq: generic uncertainty quantification (numpy/scipy/chaospy/dask; nothing bus-specific).

- :mod:`~busuq.uq.distributions`: 1-D input distributions in physical units.
- :mod:`~busuq.uq.io`: the ``busuq.distribution`` JSON format, named built-ins, fitting.
"""

from __future__ import annotations

from busuq.uq.distributions import (
    KDE,
    Distribution,
    Empirical,
    FromScipy,
    Histogram,
    Normal,
    SkewNormal,
    Truncated,
    as_rng,
    check_density_values,
)
from busuq.uq.io import (
    BUILTIN_NAMES,
    fit_distribution,
    from_dict,
    goodness_of_fit,
    load_distribution,
    save_distribution,
    write_json_atomic,
)

__all__ = [
    "BUILTIN_NAMES",
    "KDE",
    "Distribution",
    "Empirical",
    "FromScipy",
    "Histogram",
    "Normal",
    "SkewNormal",
    "Truncated",
    "as_rng",
    "check_density_values",
    "fit_distribution",
    "from_dict",
    "goodness_of_fit",
    "load_distribution",
    "save_distribution",
    "write_json_atomic",
]
