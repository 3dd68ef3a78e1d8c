"""Bus mass identification from CAN / telematics logs (installed as ``busuq.estimation``).

Modules: :mod:`~busuq.estimation.bus` (spec and Eq. 14 force model),
:mod:`~busuq.estimation.simulate` (CAN-log simulator), :mod:`~busuq.estimation.logs` (CSV
format, validation, preprocessing), :mod:`~busuq.estimation.rls`,
:mod:`~busuq.estimation.physics` (least squares and features), :mod:`~busuq.estimation.dnn`
(paper DNN and physics-informed ensemble; imports torch), :mod:`~busuq.estimation.calibrate`,
:mod:`~busuq.estimation.fleet`, :mod:`~busuq.estimation.evaluate`,
:mod:`~busuq.estimation.model_io` (model directories, :class:`MassModel`); for route
memory :mod:`~busuq.estimation.road_profile` (the road from the suspension's sensors) and
:mod:`~busuq.estimation.localisation` (the position from odometry and a GNSS-like fix).

Depends on numpy, scipy and torch only; never on ``busuq.envs`` or ``busuq.uq``.
"""

from busuq.estimation.bus import NOMINAL, BusSpec, BusVariation, TripConditions
from busuq.estimation.logs import Log, Prepared, preprocess, read_log, write_log
from busuq.estimation.rls import RLSEstimator
from busuq.estimation.simulate import simulate_batch

__all__ = [
    "NOMINAL",
    "BusSpec",
    "BusVariation",
    "TripConditions",
    "Log",
    "Prepared",
    "preprocess",
    "read_log",
    "write_log",
    "RLSEstimator",
    "simulate_batch",
]
