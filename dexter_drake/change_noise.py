"""The sampling noise of a Gaussian covariance estimate's change between successive samples.

A model that has stopped learning still changes: its sample covariance S_n moves
with every new sample even when the samples are independent draws from one fixed
N(mu, Sigma). Under that hypothesis the change of the log-trace magnitude
(`affordance.variance_magnitude(kind="log_trace")`) from n - 1 to n samples is

    log(tr S_n / tr S_(n-1)) = log((n-2)/(n-1)) + log(1 + Q / T),

with Q the new sample's squared distance from the old mean (scaled by (n-1)/n; its
trace-form has mean tr Sigma and variance 2 tr Sigma^2) and T = tr of the old
scatter matrix (mean (n-2) tr Sigma), independent of Q. To first order in 1/n the
change has mean 0 and standard deviation

    s_n = sqrt(2 / d_eff) / (n - 2),   d_eff = (tr Sigma)^2 / tr(Sigma^2),

the effective dimension d_eff lying between 1 (one direction carries all the
variance) and d (isotropic). For an isotropic Sigma the change is exact:
Q / T = F / (n - 2) with F ~ F(d, d (n - 2)). The derivation, and the log-det
case, are in docs/interpretation.md ("a quiescence test that accounts for the
estimate's own sampling noise").
"""

from __future__ import annotations

import math

import numpy as np


def effective_dimension(covariance: np.ndarray) -> float:
    """(tr C)^2 / tr(C^2): how many directions carry the variance (1..d; NaN for C = 0)."""
    c = np.asarray(covariance, dtype=float)
    t = float(np.trace(c))
    t2 = float(np.sum(c * c))  # tr(C^2) = sum of squared entries for a symmetric C
    return t * t / t2 if t2 > 0.0 else math.nan


def log_trace_change_spread(n: int, d_eff: float) -> float:
    """s_n: the standard deviation of a stationary model's log-trace change at its n-th sample.

    Args:
        n: the sample count after the update; below 3 no change between two data
            estimates exists yet and the spread is infinite.
        d_eff: the covariance's effective dimension (`effective_dimension`), >= 1;
            NaN or < 1 (a degenerate estimate) counts as 1, the largest spread.
    """
    if n < 3:
        return math.inf
    d = d_eff if math.isfinite(d_eff) and d_eff >= 1.0 else 1.0
    return math.sqrt(2.0 / d) / (n - 2)
