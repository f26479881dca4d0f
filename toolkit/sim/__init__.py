"""Closed-loop simulation of the paper's spacecraft (truth, sensors, control). Never imports estimators.

Entry point: :func:`toolkit.sim.closed_loop.simulate` (scenario -> arrays per
channel). The loop is closed by an :class:`toolkit.sim.onboard.OnboardEstimator`
(the ideal one by default). Concept modules: ``orbit``, ``sun``, ``dynamics``,
``sensors``, ``control``; compiled kernels in ``kernels``.
"""

from toolkit.sim.closed_loop import SimEvent, SimOutput, simulate
from toolkit.sim.onboard import IdealEstimator, OnboardEstimate, OnboardEstimator

__all__ = [
    "IdealEstimator",
    "OnboardEstimate",
    "OnboardEstimator",
    "SimEvent",
    "SimOutput",
    "simulate",
]
