"""The statistics of the claims: intervals, one-sided tests, Holm's correction, the verdict.

The unit of replication is a seed: one seed's 25 trials are one run of the
paper's experiment (the paper's figures are statistics of 25 trials), so a
claim's value on a seed is `Claim.estimate` of that seed's trials. Over S >= 2
seeds:

* `estimate` is the mean of the seeds' values and [`ci_low`, `ci_high`] its 95 %
  bootstrap interval (scipy.stats.bootstrap, BCa, resampling seeds). Each
  seed's value is itself computed from its own trials, so the spread of the
  seeds' values carries the trials' sampling noise as well as the seeds':
  resampling the top level of a two-level design is the standard
  (Davison & Hinkley 1997, Sec. 3.8) and does not understate the interval;
* the direction is tested one-sided on the seeds' mean contrasts
  (scipy.stats.wilcoxon, alternative "greater": H0 the contrast's median is
  <= 0); a claim with several contrasts (an ordering a < b < c, or "rises then
  falls") takes the largest of their p-values (an intersection-union test:
  every part must hold).

With one seed (a physics run) the trials are the units instead: the interval
resamples trials (percentile bootstrap of the estimate) and the tests take
the trials' contrasts.

`holm` corrects the p-values of one run's claims together. `verdict` is the
issue's rule: "reproduced" when the direction holds with a corrected p < 0.01
and, where the paper gives a value or range, the paper's value lies in the
interval (a range: it overlaps the interval); "direction only" when the
direction holds and the magnitude does not; "not reproduced" otherwise. A claim
the paper gives only as a magnitude (no direction, p null) is "reproduced" when
the paper's value lies in the interval, else "not reproduced".
"""

from __future__ import annotations

import math
import warnings
from typing import Mapping, Sequence

import numpy as np
from scipy import stats

from dexter_drake.claims import Claim, Trials

#: Significance level of the verdict (on Holm-corrected p-values).
ALPHA = 0.01
CONFIDENCE = 0.95
N_RESAMPLES = 9999
#: The bootstrap's random stream, fixed: the same runs give the same interval.
BOOTSTRAP_SEED = 20090601

VERDICTS = ("reproduced", "direction only", "not reproduced")


def holm(p_values: Sequence[float | None]) -> list[float | None]:
    """Holm's step-down adjusted p-values (None entries are left out and stay None).

    The i-th smallest of m p-values becomes max over j <= i of min(1, (m - j + 1) p_(j)).
    """
    index = [i for i, p in enumerate(p_values) if p is not None]
    out: list[float | None] = [None] * len(p_values)
    m = len(index)
    running = 0.0
    for rank, i in enumerate(sorted(index, key=lambda i: p_values[i])):
        running = max(running, min(1.0, (m - rank) * float(p_values[i])))
        out[i] = running
    return out


def one_sided_p(values: Sequence[float]) -> float:
    """p-value of H0 "median <= 0" against "> 0" (Wilcoxon signed-rank; NaN ignored).

    No non-zero value: 1 (no evidence of a direction).
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not np.any(v != 0.0):
        return 1.0
    return float(stats.wilcoxon(v, alternative="greater", zero_method="wilcox").pvalue)


def bootstrap_interval(values: Sequence[float]) -> tuple[float, float]:
    """95 % BCa bootstrap interval of the mean of `values` (NaN ignored; NaN if < 2 values)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return math.nan, math.nan
    if np.all(v == v[0]):
        return float(v[0]), float(v[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ci = stats.bootstrap((v,), np.mean, confidence_level=CONFIDENCE, n_resamples=N_RESAMPLES,
                             method="BCa", random_state=np.random.default_rng(BOOTSTRAP_SEED)).confidence_interval
        if not (math.isfinite(ci.low) and math.isfinite(ci.high)):
            ci = stats.bootstrap((v,), np.mean, confidence_level=CONFIDENCE, n_resamples=N_RESAMPLES,
                                 method="percentile",
                                 random_state=np.random.default_rng(BOOTSTRAP_SEED)).confidence_interval
    return float(ci.low), float(ci.high)


def _trial_interval(claim: Claim, trials: Trials) -> tuple[float, float]:
    """One seed: percentile bootstrap of the estimate over its trials (NaN if < 2 trials: a
    one-trial robot run has no spread to resample)."""
    if trials.count < 2:
        return math.nan, math.nan

    def statistic(index):
        return claim.estimate(trials.subset(index.astype(int)))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = stats.bootstrap((np.arange(trials.count, dtype=float),), statistic, vectorized=False,
                              confidence_level=CONFIDENCE, n_resamples=1999, method="percentile",
                              random_state=np.random.default_rng(BOOTSTRAP_SEED))
    lo, hi = res.confidence_interval
    return (float(lo), float(hi)) if math.isfinite(lo) and math.isfinite(hi) else (math.nan, math.nan)


def _mean_contrasts(c: np.ndarray) -> np.ndarray:
    """(k,) means over trials of (T, k) contrasts (NaN where no trial defines one)."""
    return np.array([np.nanmean(c[:, j]) if np.isfinite(c[:, j]).any() else np.nan for j in range(c.shape[1])])


def measure(claim: Claim, runs: Sequence[Trials]) -> dict:
    """A claim on several seeds' runs: estimate, interval, seeds holding, raw p-value."""
    values = np.array([claim.estimate(t) for t in runs], float)
    finite = values[np.isfinite(values)]
    estimate = float(np.mean(finite)) if len(finite) else math.nan
    if len(runs) == 1:
        low, high = _trial_interval(claim, runs[0])
    else:
        low, high = bootstrap_interval(values)
    p = None
    direction = [True] * len(runs)
    if claim.contrasts is not None:
        per_seed = [claim.contrasts(t) for t in runs]
        means = np.stack([_mean_contrasts(c) for c in per_seed])  # (S, k)
        direction = [bool(np.all(m > 0.0)) for m in means]
        units = per_seed[0] if len(runs) == 1 else means
        p = max(one_sided_p(units[:, j]) for j in range(units.shape[1]))
    holding = 0
    for ok, v in zip(direction, values):
        mag = claim.magnitude_holds(float(v))
        holding += int(ok and mag is not False)
    return {"id": claim.id, "experiment": claim.experiment, "text": claim.text,
            "paper": list(claim.paper) if isinstance(claim.paper, tuple) else claim.paper,
            "unit": claim.unit, "measure": claim.measure,
            "estimate": estimate, "ci_low": low, "ci_high": high, "seed_values": values.tolist(),
            "seeds_holding": holding, "seeds": len(runs), "trials": int(sum(t.count for t in runs)),
            "p_raw": p}


def paper_in_interval(paper: float | Sequence[float] | None, low: float, high: float) -> bool | None:
    """The paper's value inside [low, high] (a range: overlapping it); None: no value."""
    if paper is None:
        return None
    lo, hi = (paper, paper) if not isinstance(paper, (list, tuple)) else paper
    if not (math.isfinite(low) and math.isfinite(high)):
        return False
    return float(lo) <= high and float(hi) >= low


def verdict(p_value: float | None, paper: float | Sequence[float] | None, low: float, high: float,
            alpha: float = ALPHA) -> str:
    """The issue's verdict from a corrected p-value (None: no direction) and the interval."""
    inside = paper_in_interval(paper, low, high)
    if p_value is None:
        return "reproduced" if inside else "not reproduced"
    if not p_value < alpha:
        return "not reproduced"
    return "direction only" if inside is False else "reproduced"


def evaluate(claims: Sequence[Claim], runs: Mapping[str, Sequence[Trials]]) -> list[dict]:
    """Every claim whose experiment was run: measured, Holm-corrected together, judged.

    Args:
        claims: the claims to judge (e.g. `claims.CLAIMS`).
        runs: experiment -> one `Trials` per seed.
    """
    rows = [measure(c, runs[c.experiment]) for c in claims if c.experiment in runs and runs[c.experiment]]
    for row, p in zip(rows, holm([r["p_raw"] for r in rows])):
        row["p_value"] = p
        row["verdict"] = verdict(p, row["paper"], row["ci_low"], row["ci_high"])
    return rows
