"""busuq.uq: generic uncertainty quantification (numpy/scipy/chaospy/dask; nothing bus-specific).

- :mod:`~busuq.uq.distributions`: 1-D input distributions in physical units.
- :mod:`~busuq.uq.deconvolution`: distributions of true values behind noisy measurements.
- :mod:`~busuq.uq.io`: the ``busuq.distribution`` JSON format, named built-ins, fitting.
- :mod:`~busuq.uq.sampling`: rejection sampling, inverse-CDF and QMC (Sobol, Halton) points.
- :mod:`~busuq.uq.propagation`: Monte Carlo, QMC and polynomial chaos (chaospy) propagation.
- :mod:`~busuq.uq.statistics`: envelopes, MVR/MMR, PDFs at instants, resonance peaks.
- :mod:`~busuq.uq.campaign`: chunked, resumable campaigns, serial or on Dask.
"""

from __future__ import annotations

from busuq.uq.campaign import (
    CampaignResult,
    campaign_inputs,
    check_dask,
    dask_client,
    load_campaign,
    run_campaign,
    sample_seeds,
)
from busuq.uq.deconvolution import (
    DECONVOLUTION_KINDS,
    DeconvolutionResult,
    DeconvolvedFit,
    fit_deconvolved,
    marginal_pit,
)
from busuq.uq.distributions import (
    KDE,
    BoundedKDE,
    Distribution,
    Empirical,
    FromScipy,
    Histogram,
    Joint,
    Mixture,
    Normal,
    PointMass,
    SkewNormal,
    Truncated,
    as_joint,
    as_rng,
    check_density_values,
    outside_probability,
    restrict,
)
from busuq.uq.io import (
    BUILTIN_NAMES,
    fit_distribution,
    from_dict,
    goodness_of_fit,
    load_distribution,
    save_distribution,
)
from busuq.uq.propagation import (
    PROPAGATION_METHODS,
    PCEResult,
    SampleResult,
    from_chaospy,
    loo_errors,
    monte_carlo,
    n_terms,
    pce,
    propagate,
    quasi_monte_carlo,
    to_chaospy,
)
from busuq.uq.sampling import (
    SAMPLING_METHODS,
    RejectionResult,
    inverse_cdf_sample,
    rejection_sample,
    sample_inputs,
    uniform_points,
)
from busuq.uq.statistics import (
    kde_pdf,
    mixture_moments,
    mmr,
    mvr,
    mvr_mmr,
    mvr_mmr_from_moments,
    pdfs_at,
    peak_statistics,
    response_statistics,
)

__all__ = [
    "BUILTIN_NAMES",
    "BoundedKDE",
    "CampaignResult",
    "DECONVOLUTION_KINDS",
    "DeconvolutionResult",
    "DeconvolvedFit",
    "Distribution",
    "Empirical",
    "FromScipy",
    "Histogram",
    "Joint",
    "KDE",
    "Mixture",
    "Normal",
    "PCEResult",
    "PROPAGATION_METHODS",
    "PointMass",
    "RejectionResult",
    "SAMPLING_METHODS",
    "SampleResult",
    "SkewNormal",
    "Truncated",
    "as_joint",
    "as_rng",
    "campaign_inputs",
    "check_dask",
    "check_density_values",
    "dask_client",
    "fit_deconvolved",
    "fit_distribution",
    "from_chaospy",
    "from_dict",
    "goodness_of_fit",
    "inverse_cdf_sample",
    "kde_pdf",
    "load_campaign",
    "load_distribution",
    "marginal_pit",
    "mmr",
    "loo_errors",
    "monte_carlo",
    "mvr",
    "mvr_mmr",
    "mixture_moments",
    "mvr_mmr_from_moments",
    "n_terms",
    "pce",
    "pdfs_at",
    "peak_statistics",
    "propagate",
    "quasi_monte_carlo",
    "rejection_sample",
    "response_statistics",
    "outside_probability",
    "restrict",
    "run_campaign",
    "sample_inputs",
    "sample_seeds",
    "save_distribution",
    "to_chaospy",
    "uniform_points",
]
