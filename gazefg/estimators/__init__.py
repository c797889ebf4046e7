"""Estimators behind the :class:`~gazefg.belief.Belief` interface, registered by name.

Adding one is one new module and one line in :data:`ESTIMATORS`; it is imported only when made.
"""

from __future__ import annotations

import numpy as np

from ..belief import Belief
from ..registry import Registry

__all__ = ["ESTIMATORS", "make_estimator"]

#: name → "module:Class". Constructors take ``(prior_means, prior_covs, *, control_cov, ...)``.
ESTIMATORS = Registry(
    "estimator",
    {
        "ekf": "gazefg.estimators.ekf:EkfBelief",
        "ekf-slam": "gazefg.estimators.ekf_slam:EkfSlamBelief",
        "smoother": "gazefg.estimators.smoother:SmootherBelief",
    },
    context=("prior_means", "prior_covs", "control_cov"),
)


def make_estimator(name: str, prior_means: np.ndarray, prior_covs: np.ndarray, **params) -> Belief:
    """Build the estimator ``name`` from a prior — means (N, 2), m, covariances (N, 2, 2), m², in the
    robot frame at the start — and its keyword parameters (``control_cov`` and its own config keys).
    An unknown parameter is a :class:`~gazefg.errors.ConfigError`."""
    return ESTIMATORS.make(name, prior_means, prior_covs, **params)
