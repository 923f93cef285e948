"""Affordance models M(a) = Pr(f | r_mmi, a): one multivariate Gaussian per action.

Paper, Sec. III and IV: each model is a Gaussian over the features f measured
immediately before action a ran, "initialized with zero mean and unit
variance", and updated only after an execution of a that earned MMI reward. The
confidence in a model is summarised by its variance magnitude Sigma(M) and by
the change Sigma-dot of that magnitude between successive updates.

The estimate is incremental and numerically stable (Welford's algorithm in its
multivariate form: the running mean and the scatter matrix about it, never the
raw sums of squares). How the unit-variance prior enters and how the
magnitude of a covariance is taken are choices the paper leaves open; both are
parameters here (`ModelConfig`) and are discussed in docs/interpretation.md.

Models save and load as JSON (the robot's memory), written atomically.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.special import chdtrc, chdtri  # the chi-square survival function and its inverse, fast ufuncs

from dexter_drake.atomic_io import write_json
from dexter_drake.bounded_parse import parse_json
from dexter_drake.errors import ConfigError, read_input_text
from dexter_drake.scenario import Exploration
from dexter_drake.state_layout import StateLayout

#: How the "zero mean, unit variance" initialisation enters the estimate.
#:   "pseudo":  the prior counts as `prior_weight` pseudo-observations with mean 0
#:              and covariance I, pooled with the data (a conjugate-style
#:              estimate: the prior fades as 1 / (n + prior_weight)).
#:   "replace": the prior is the model until there are two samples; from then on
#:              the model is the sample estimate alone.
PRIORS = ("pseudo", "replace")

#: How a covariance becomes the scalar Sigma(M) ("the magnitude of the variance
#: across all dimensions", Sec. III-A).
#:   "trace":     sum of the variances (units^2; sensitive to the largest scale).
#:   "geometric": det(C)^(1/d), the geometric mean of the eigenvalues.
#:   "frobenius": the Frobenius norm of C.
#:   "std_sum":   sum of the per-dimension standard deviations sqrt(C_ii).
#:   "log_trace": the logarithm of the trace, so that Sigma-dot is the relative
#:                change log(tr C_n / tr C_{n-1}): scale-free, each model's
#:                change measured against its own variance (a reading of the
#:                mechanism, docs/interpretation.md).
MAGNITUDES = ("trace", "geometric", "frobenius", "std_sum", "log_trace")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """How a Gaussian affordance model turns samples into Sigma(M).

    Attributes:
        prior: one of `PRIORS`.
        prior_weight: pseudo-observation count of the unit-variance prior
            (used by "pseudo"), > 0.
        magnitude: one of `MAGNITUDES`.
        feature_scale: per-dimension scale the features are divided by before
            they enter the model (e.g. 100 pixels, 0.1 m), so that the prior's
            "unit variance" means one scale unit and dimensions in different
            units are comparable. Empty: no scaling.
    """

    prior: str = Exploration.prior  # the one default: the scenario's `exploration:` block
    prior_weight: float = 1.0
    magnitude: str = Exploration.magnitude
    feature_scale: tuple[float, ...] = ()

    def __post_init__(self):
        if self.prior not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {self.prior!r}")
        if self.magnitude not in MAGNITUDES:
            raise ValueError(f"magnitude must be one of {MAGNITUDES}, got {self.magnitude!r}")
        if not (math.isfinite(self.prior_weight) and self.prior_weight > 0.0):
            raise ValueError(f"prior_weight must be finite and > 0, got {self.prior_weight}")
        if any(not (math.isfinite(s) and s > 0.0) for s in self.feature_scale):
            raise ValueError(f"feature_scale entries must be finite and > 0, got {self.feature_scale}")


def variance_magnitude(covariance: np.ndarray, kind: str = "trace") -> float:
    """Sigma(M): a scalar magnitude of a covariance matrix (see `MAGNITUDES`).

    Args:
        covariance: symmetric positive semi-definite (d, d) matrix.
        kind: one of `MAGNITUDES`.
    """
    c = np.asarray(covariance, dtype=float)
    if kind == "trace":
        return float(np.trace(c))
    if kind == "log_trace":
        t = float(np.trace(c))
        return math.log(t) if t > 0.0 else math.log(np.finfo(float).tiny)
    if kind == "frobenius":
        return float(np.linalg.norm(c))
    if kind == "std_sum":
        return float(np.sum(np.sqrt(np.clip(np.diag(c), 0.0, None))))
    if kind == "geometric":
        sign, logdet = np.linalg.slogdet(c)
        if sign <= 0:
            return 0.0
        return float(np.exp(logdet / c.shape[0]))
    raise ValueError(f"unknown magnitude {kind!r}; known: {', '.join(MAGNITUDES)}")


#: Said once per process (Python's warning registry keys on the text) however often it happens.
NON_FINITE_WARNING = ("affordance model: an update that would have made the model non-finite was "
                      "rejected (the model keeps its previous estimate; see rejected_updates)")


def fold_in(count: int, mean: np.ndarray, scatter: np.ndarray,
            x: np.ndarray) -> tuple[int, np.ndarray, np.ndarray] | None:
    """One Welford step: (count + 1, mean, scatter) with sample `x` folded in (model units).

    Returns None, changing nothing, when the result would not be finite (a sample
    so far out that its square overflows): NaN or inf never enters a model.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _fold_in(count, mean, scatter, x)


def _fold_in(count: int, mean: np.ndarray, scatter: np.ndarray,
             x: np.ndarray) -> tuple[int, np.ndarray, np.ndarray] | None:
    """`fold_in` without its floating-point error state (the caller sets it)."""
    n = count + 1
    delta = x - mean
    new_mean = mean + delta / n
    new_scatter = scatter + delta[:, None] * (x - new_mean)  # = np.outer(delta, x - new_mean)
    new_scatter = 0.5 * (new_scatter + new_scatter.T)
    # A non-finite mean entry j makes x - new_mean non-finite at j (x - inf, x - NaN, inf - inf),
    # so column j of the product, and of the symmetrised scatter, is non-finite: one test suffices.
    if not _all_finite(new_scatter):
        return None
    return n, new_mean, new_scatter


def _all_finite(a: np.ndarray) -> bool:
    """np.isfinite(a).all(), in one reduction when the sum is finite (a NaN or inf entry always
    makes it non-finite; a finite sum's overflow falls back to the test)."""
    return math.isfinite(sum(a.ravel().tolist())) or bool(np.isfinite(a).all())


def _covariance(config: ModelConfig, dim: int, n: int, m: np.ndarray, scatter: np.ndarray) -> np.ndarray:
    """The model's covariance from its count, data mean and scatter (see `covariance`)."""
    if config.prior == "pseudo":
        w = config.prior_weight
        c = (w * np.eye(dim) + scatter + (w * n / (w + n)) * np.outer(m, m)) / (w + n)
    elif n < 2:
        c = np.eye(dim)
    else:
        c = scatter / (n - 1)
    return 0.5 * (c + c.T)


_LOG_TINY = math.log(np.finfo(float).tiny)


def _magnitude(config: ModelConfig, dim: int, n: int, m: np.ndarray, scatter: np.ndarray) -> float:
    """variance_magnitude(_covariance(...), config.magnitude). The trace of the "replace" sample
    covariance S / (n - 1) is summed from S's diagonal (the symmetrised matrix has the same
    diagonal, and the sum runs over the same numbers in the same order: the same bits)."""
    if config.prior == "replace" and n >= 2 and config.magnitude in ("trace", "log_trace"):
        if dim < 8:  # in Python floats: numpy sums fewer than 8 numbers one after another from 0.0, as here
            diagonal = [v / (n - 1) for v in scatter.diagonal().tolist()]
            finite = all(math.isfinite(v + v) for v in diagonal)
            t = 0.0
            for v in diagonal:
                t += v
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                c = np.diagonal(scatter) / (n - 1)
                finite, t = _all_finite(c + c), float(c.sum())
        if finite:  # 0.5 (c + c^T) keeps the diagonal, unless c + c overflows
            if config.magnitude == "trace":
                return t
            return math.log(t) if t > 0.0 else _LOG_TINY
    return variance_magnitude(_covariance(config, dim, n, m, scatter), config.magnitude)


#: (config, dim, count, regulariser, mean bytes, scatter bytes) -> (C + regulariser I)^-1,
#: feature scale, mean (read-only): `GaussianAffordanceModel._surprise_factor`'s shared cache.
_SURPRISE_FACTORS: dict[tuple, tuple] = {}


@functools.lru_cache(maxsize=64)
def _scaled_identity(dim: int, regulariser: float) -> np.ndarray:
    """regulariser * I (d, d), read-only (made once per size: the surprise check adds it to every
    new covariance)."""
    out = regulariser * np.eye(dim)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def chi2_survival_band(dim: int, alpha: float) -> tuple[float, float]:
    """(low, high), squared distances about the alpha quantile of a chi-square with `dim` degrees
    of freedom, such that chdtrc(dim, d2) >= alpha for every d2 <= low and < alpha for every
    d2 >= high, as computed: the surprise test `p < alpha` needs no p-value outside [low, high].

    low and high are the quantile -/+ 1e-6 of it, and each is checked to give a p-value at
    least 1e-9 (relative) on its side of alpha; the chi-square survival is strictly decreasing
    and chdtrc's relative error is about 1e-14, so no d2 beyond either bound can compute to
    the other side. Alpha outside (0, 1), or a check that fails: (-inf, inf), always computed.
    """
    if not 0.0 < alpha < 1.0:
        return -math.inf, math.inf
    quantile = float(chdtri(float(dim), alpha))
    low, high = quantile * (1.0 - 1e-6), quantile * (1.0 + 1e-6)
    if not (math.isfinite(quantile) and float(chdtrc(float(dim), low)) >= alpha * (1.0 + 1e-9)
            and float(chdtrc(float(dim), high)) <= alpha * (1.0 - 1e-9)):
        return -math.inf, math.inf
    return low, high


try:  # the LAPACK inverse np.linalg.inv calls, without the argument checks around it (2/3 of its cost)
    from numpy.linalg import _umath_linalg
except ImportError:  # pragma: no cover - another numpy: np.linalg.inv itself
    _umath_linalg = None


def _inverse(a: np.ndarray, regulariser: float) -> np.ndarray:
    """np.linalg.inv(a) for a = C + regulariser I (C a finite covariance), the same bits: for
    regulariser > 0, a is positive definite, so numpy's own LAPACK call cannot meet the singular
    matrix its wrapper checks for; otherwise, or if anything is not finite, the wrapper itself."""
    if _umath_linalg is not None and regulariser > 0.0 and math.isfinite(regulariser) and a.dtype == np.float64:
        out = _umath_linalg.inv(a, signature="d->d")
        if _all_finite(out):
            return out
    return np.linalg.inv(a)


@functools.lru_cache(maxsize=64)
def _scale_array(feature_scale: tuple[float, ...]) -> np.ndarray:
    """`feature_scale` as a read-only array (made once: scaling runs for every feature vector)."""
    out = np.asarray(feature_scale, dtype=float)
    out.flags.writeable = False
    return out


@dataclasses.dataclass
class GaussianAffordanceModel:
    """An incrementally estimated Gaussian Pr(f | r_mmi, a).

    Attributes:
        dim: feature dimension d.
        config: prior, magnitude and feature scaling.
        count: number of successful executions folded in (n).
        data_mean: running mean of the (scaled) samples, (d,).
        scatter: sum over samples of (f - mean)(f - mean)^T, (d, d) (Welford).
        magnitude: Sigma(M) after the latest update.
        change: Sigma(M_n) - Sigma(M_{n-1}) of the latest update (NaN before
            the first update).
        rejected_updates: updates refused because they would have made the
            mean, scatter or magnitude non-finite (`fold_in`); a run reports
            any as an error rather than a normal-looking result.
    """

    dim: int
    config: ModelConfig = dataclasses.field(default_factory=ModelConfig)
    count: int = 0
    data_mean: np.ndarray = None  # type: ignore[assignment]
    scatter: np.ndarray = None  # type: ignore[assignment]
    magnitude: float = float("nan")
    change: float = float("nan")
    rejected_updates: int = 0
    _surprise: tuple | None = dataclasses.field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.dim < 1:
            raise ValueError(f"dim must be >= 1, got {self.dim}")
        if self.config.feature_scale and len(self.config.feature_scale) != self.dim:
            raise ValueError(f"feature_scale has {len(self.config.feature_scale)} entries for dim {self.dim}")
        if self.data_mean is None:
            self.data_mean = np.zeros(self.dim)
        if self.scatter is None:
            self.scatter = np.zeros((self.dim, self.dim))
        if not math.isfinite(self.magnitude):
            self.magnitude = variance_magnitude(self.covariance(), self.config.magnitude)

    # -- estimates --------------------------------------------------------
    def mean(self) -> np.ndarray:
        """Mean of the model, in scaled feature units."""
        if self.config.prior == "pseudo":
            w = self.config.prior_weight
            return self.count * self.data_mean / (self.count + w)
        return self.data_mean.copy() if self.count >= 1 else np.zeros(self.dim)

    def covariance(self) -> np.ndarray:
        """Covariance of the model, in scaled feature units squared.

        "pseudo" pools the prior's w pseudo-samples (mean 0, covariance I) with
        the data: C = (w I + S + w n / (w + n) m m^T) / (w + n), the pooled
        covariance of two sample sets (S the data scatter, m the data mean).
        "replace" is I until n >= 2, then the unbiased sample covariance S/(n-1).
        """
        return _covariance(self.config, self.dim, self.count, self.data_mean, self.scatter)

    def scale(self, features: Sequence[float]) -> np.ndarray:
        """Features in model units (divided by `config.feature_scale`)."""
        f = np.asarray(features, dtype=float).reshape(-1)
        if f.shape[0] != self.dim:
            raise ValueError(f"expected {self.dim} features, got {f.shape[0]}")
        return f / _scale_array(self.config.feature_scale) if self.config.feature_scale else f

    # -- learning ---------------------------------------------------------
    def update(self, features: Sequence[float]) -> float:
        """Folds in one successful execution's features; returns Sigma-dot.

        An update whose result would not be finite (e.g. a feature that overflows
        its scale) is rejected: counted in `rejected_updates`, warned about once,
        and the model is left as it was (Sigma-dot 0).

        Raises:
            ValueError: on a wrong size or a non-finite feature (NaN never enters).
        """
        raw = features
        if not (type(raw) is np.ndarray and raw.ndim == 1 and raw.dtype == np.float64):
            raw = np.asarray(features, dtype=float).reshape(-1)
        if not _all_finite(raw):
            raise ValueError(f"non-finite features {raw}")
        if raw.shape[0] != self.dim:
            raise ValueError(f"expected {self.dim} features, got {raw.shape[0]}")
        with np.errstate(over="ignore", invalid="ignore"):
            # A scaled feature that overflows makes the folded mean non-finite, so `_fold_in`
            # rejects it as it rejects any other non-finite result.
            x = raw / _scale_array(self.config.feature_scale) if self.config.feature_scale else raw
            folded = _fold_in(self.count, self.data_mean, self.scatter, x)
        if folded is not None:
            magnitude = _magnitude(self.config, self.dim, *folded)
            if math.isfinite(magnitude) and math.isfinite(magnitude - self.magnitude):
                self.change = magnitude - self.magnitude
                self.count, self.data_mean, self.scatter = folded
                self.magnitude = magnitude
                self._surprise = None
                return self.change
        self.rejected_updates += 1
        warnings.warn(NON_FINITE_WARNING, RuntimeWarning, stacklevel=2)
        self.change = 0.0
        return self.change

    def predicted_change(self, features: Sequence[float]) -> float:
        """Sigma-dot the model would show if `features` were folded in (NaN if undefined).

        This is how a robot can notice, before acting, that the context it
        perceives now would change its model: the "surprise" check of the
        model exploration program (docs/interpretation.md).
        """
        x = np.asarray(features, dtype=float).reshape(-1)
        if x.shape[0] != self.dim or not np.all(np.isfinite(x)):
            return float("nan")
        trial = self.copy()
        return trial.update(x)

    def context_p_value(self, features: Sequence[float], regulariser: float = 1.0) -> float:
        """How well perceived `features` fit the model: Pr(d2 >= observed) under it.

        d2 is the squared Mahalanobis distance of the (scaled) features from the
        model mean under C + regulariser * I (the regulariser, one resolution
        unit squared, keeps a young model's small covariance from making every
        context surprising); the p-value is that of a chi-square with d degrees
        of freedom. NaN when the features are undefined or the model has fewer
        than two samples (it has no estimate to be surprised by).
        """
        d2 = self._context_distance(features, regulariser)
        return d2 if d2 != d2 else float(chdtrc(float(self.dim), d2))  # (NaN: chdtrc's NaN too)

    def context_surprise(self, features: Sequence[float], alpha: float, regulariser: float = 1.0) -> float:
        """`context_p_value` as the surprise test `p < alpha` reads it: NaN where the p-value is,
        else a number below `alpha` exactly when the p-value is. That is the p-value itself
        where d2 lies near the chi-square's alpha quantile, and 0.0 (beyond it) or 1.0 (within
        it) elsewhere, where the p-value is not computed (`chi2_survival_band`)."""
        d2 = self._context_distance(features, regulariser)
        if d2 != d2:
            return d2
        low, high = chi2_survival_band(self.dim, float(alpha))
        if d2 <= low:
            return 1.0
        if d2 >= high:
            return 0.0
        return float(chdtrc(float(self.dim), d2))

    def _context_distance(self, features: Sequence[float], regulariser: float) -> float:
        """d2 of `context_p_value` (squared scaled units; inf where the p-value is 0), NaN where
        the p-value is NaN (no features, too few samples)."""
        x = features
        if not (type(x) is np.ndarray and x.ndim == 1 and x.dtype == np.float64):
            x = np.asarray(features, dtype=float).reshape(-1)
        if self.count < 2 or x.shape[0] != self.dim:
            return math.nan
        c = self._surprise
        if (c is None or c[0] is not self.data_mean or c[1] is not self.scatter or c[2] != self.count
                or c[3] != regulariser):
            c = self._surprise_factor(regulariser)
        inverse, scale, mean = c[4:]
        r = (x / scale if scale is not None else x) - mean  # = self.scale(x) - self.mean()
        d2 = float(r.dot(inverse.dot(r)))  # = r @ (inverse @ r): the same products
        if not math.isfinite(d2) and not _all_finite(x):  # (a NaN or inf feature gives a non-finite d2)
            return math.nan
        return d2

    def _surprise_factor(self, regulariser: float) -> tuple:
        """Caches (C + regulariser I)^-1, the feature scale and the mean until the next update
        (the surprise check asks for them at every step), keyed by the model's own arrays.
        A model rebuilt from the same numbers (a Drake state vector read back) finds them in
        `_SURPRISE_FACTORS`, keyed by those numbers' bytes."""
        key = (self.config, self.dim, self.count, regulariser, self.data_mean.tobytes(), self.scatter.tobytes())
        made = _SURPRISE_FACTORS.get(key)
        if made is None:
            inverse = _inverse(self.covariance() + _scaled_identity(self.dim, regulariser), regulariser)
            mean = self.mean()
            inverse.flags.writeable = mean.flags.writeable = False
            made = (inverse, _scale_array(self.config.feature_scale) if self.config.feature_scale else None, mean)
            if len(_SURPRISE_FACTORS) >= 256:
                _SURPRISE_FACTORS.clear()
            _SURPRISE_FACTORS[key] = made
        self._surprise = (self.data_mean, self.scatter, self.count, regulariser) + made
        return self._surprise

    def copy(self) -> "GaussianAffordanceModel":
        out = GaussianAffordanceModel(self.dim, self.config, self.count, self.data_mean.copy(),
                                      self.scatter.copy(), self.magnitude, self.change, self.rejected_updates)
        c = self._surprise
        if c is not None and c[0] is self.data_mean and c[1] is self.scatter and c[2] == self.count:
            out._surprise = (out.data_mean, out.scatter) + c[2:]  # the same model: its cache holds
        return out

    # -- memory -----------------------------------------------------------
    def to_json(self) -> dict:
        return {
            "dim": self.dim,
            "config": {"prior": self.config.prior, "prior_weight": self.config.prior_weight,
                       "magnitude": self.config.magnitude,
                       "feature_scale": list(self.config.feature_scale)},
            "count": self.count,
            "data_mean": [float(v) for v in self.data_mean],
            "scatter": [[float(v) for v in row] for row in self.scatter],
            "magnitude": self.magnitude,
            "change": None if not math.isfinite(self.change) else self.change,
            "rejected_updates": self.rejected_updates,
        }

    @classmethod
    def from_json(cls, data: Any, file: str = "<memory>", field: str = "") -> "GaussianAffordanceModel":
        """Rebuilds a model; raises ConfigError naming the field on bad data.

        Checked: dim an integer in [1, MAX_DIM]; the config's values; data_mean
        (dim,) and scatter (dim, dim) finite, the scatter symmetric and positive
        semi-definite (a sum of outer products is); count an integer >= 0;
        change null or finite.
        """
        at = (lambda k: f"{field}.{k}" if field else k)
        if not isinstance(data, dict):
            raise ConfigError(file, field, "must be an object")
        dim = data.get("dim")
        if isinstance(dim, bool) or not isinstance(dim, int) or not 1 <= dim <= MAX_DIM:
            raise ConfigError(file, at("dim"), f"must be an integer in [1, {MAX_DIM}], got {_short(dim)}")
        cfg = data.get("config", {})
        try:
            if not isinstance(cfg, dict):
                raise TypeError("must be an object")
            scale = cfg.get("feature_scale", ())
            weight = cfg.get("prior_weight", 1.0)
            if not isinstance(scale, list | tuple) or any(
                    isinstance(v, bool) or not isinstance(v, int | float) for v in [weight, *scale]):
                raise TypeError("prior_weight and feature_scale must be numbers")
            config = ModelConfig(prior=cfg.get("prior", "replace"), prior_weight=float(weight),
                                 magnitude=cfg.get("magnitude", "trace"),
                                 feature_scale=tuple(float(v) for v in scale))
        except (TypeError, ValueError) as e:
            raise ConfigError(file, at("config"), str(e)) from None
        arrays = {}
        for key, shape in (("data_mean", (dim,)), ("scatter", (dim, dim))):
            raw = data.get(key)
            if not _numeric_nest(raw, len(shape)):
                raise ConfigError(file, at(key), f"missing or not a {'list' if len(shape) == 1 else 'matrix'} "
                                                 "of numbers")
            arr = np.asarray(raw, dtype=float)
            if arr.shape != shape:
                raise ConfigError(file, at(key), f"expected shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ConfigError(file, at(key), "must be finite")
            arrays[key] = arr
        s = arrays["scatter"]
        with np.errstate(over="ignore", invalid="ignore"):
            tol = 1e-9 * max(1.0, float(np.max(np.abs(s))))
            asymmetry = float(np.max(np.abs(s - s.T)))
            lowest = float(np.linalg.eigvalsh(s)[0]) if np.isfinite(asymmetry) else -math.inf
        if not (np.isfinite(tol) and asymmetry <= tol):
            raise ConfigError(file, at("scatter"), "must be symmetric (and its entries below 1e300)")
        if lowest < -tol * dim:
            raise ConfigError(file, at("scatter"), f"must be positive semi-definite (an eigenvalue is {lowest:.3g})")
        count = data.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= 10 ** 12:
            raise ConfigError(file, at("count"), f"must be an integer in [0, 10^12], got {_short(count)}")
        change = data.get("change")
        if change is not None and (isinstance(change, bool) or not isinstance(change, int | float)
                                   or not math.isfinite(change)):
            raise ConfigError(file, at("change"), f"must be null or a finite number, got {_short(change)}")
        rejected = data.get("rejected_updates", 0)
        if isinstance(rejected, bool) or not isinstance(rejected, int) or rejected < 0:
            raise ConfigError(file, at("rejected_updates"), f"must be an integer >= 0, got {_short(rejected)}")
        try:
            model = cls(dim, config, count, arrays["data_mean"], 0.5 * (s + s.T), rejected_updates=rejected)
        except ValueError as e:  # e.g. a feature_scale that does not match dim
            raise ConfigError(file, at("config"), str(e)) from None
        model.change = float("nan") if change is None else float(change)
        return model


#: Largest feature dimension a memory may hold (the schemas' are 5 and 7).
MAX_DIM = 64
MEMORY_FORMAT = "dexter-drake affordance memory"
MEMORY_VERSION = 1


def _short(value: Any) -> str:
    """A value for an error message, never long (a list or mapping is only named)."""
    if isinstance(value, (list, dict)):
        return f"a {type(value).__name__} of {len(value)}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _numeric_nest(raw: Any, depth: int) -> bool:
    """Is `raw` a list (depth 1) or list of lists (depth 2) of numbers (not bools)?"""
    if not isinstance(raw, list):
        return False
    if depth == 1:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw)
    return all(_numeric_nest(row, depth - 1) for row in raw)


def save_memory(path: str | Path, models: dict[str, GaussianAffordanceModel]) -> None:
    """Writes the robot's affordance memory (action name -> model) atomically as JSON."""
    write_json(path, {"format": MEMORY_FORMAT, "version": MEMORY_VERSION,
                      "models": {name: m.to_json() for name, m in models.items()}})


def load_memory(path: str | Path) -> dict[str, GaussianAffordanceModel]:
    """Reads a memory written by `save_memory`; ConfigError on a corrupt file."""
    file = str(path)
    data = parse_json(read_input_text(path), file)
    if not isinstance(data, dict):
        raise ConfigError(file, "", "a memory file must hold a JSON object")
    if data.get("format") != MEMORY_FORMAT:
        raise ConfigError(file, "format", f"expected {MEMORY_FORMAT!r}, got {_short(data.get('format'))}")
    if data.get("version") != MEMORY_VERSION or isinstance(data.get("version"), bool):
        raise ConfigError(file, "version", f"this version reads {MEMORY_VERSION}, got {_short(data.get('version'))}")
    if not isinstance(data.get("models"), dict):
        raise ConfigError(file, "models", "missing or not a mapping")
    return {name: GaussianAffordanceModel.from_json(m, file, f"models.{name}")
            for name, m in data["models"].items()}


# ---------------------------------------------------------------------------
# A model and its memory as numeric state (the AffordanceMemory's discrete state).

@functools.lru_cache(maxsize=None)
def memory_layout(dim: int) -> StateLayout:
    """Layout of a `MemoryState` whose model has `dim` features.

    The model's sufficient statistics: count (n), magnitude (Sigma(M) now),
    change_defined (0 before the first update), change (Sigma-dot of the last
    update), rejected_updates (updates refused as non-finite), data_mean (d),
    scatter (d, d, row-major; Welford). Then what the
    memory saw last: outcome_id (-1: none), updated (0/1), defined (0/1),
    predicted_defined (0/1), predicted_change, context_p_defined (0/1),
    context_p. An undefined value is 0 with its flag 0: no NaN in the state.
    The model's `ModelConfig` is a parameter of the system, not state.
    """
    return StateLayout("AffordanceMemory", (
        ("count", ()), ("magnitude", ()), ("change_defined", ()), ("change", ()),
        ("rejected_updates", ()), ("data_mean", (dim,)), ("scatter", (dim, dim)),
        ("outcome_id", ()), ("updated", ()), ("defined", ()), ("predicted_defined", ()),
        ("predicted_change", ()), ("context_p_defined", ()), ("context_p", ())))


@dataclasses.dataclass
class MemoryState:
    """What an affordance memory knows: its model and what it saw last.

    Attributes:
        model: the Gaussian affordance model.
        outcome_id: the last outcome request id processed (-1: none).
        updated: whether that outcome updated the model.
        defined: whether this action's features are defined now.
        predicted_change: Sigma-dot the perceived context would cause (NaN: undefined).
        context_p: p-value of the perceived context under the model (NaN: undefined).
    """

    model: GaussianAffordanceModel
    outcome_id: int = -1
    updated: bool = False
    defined: bool = True
    predicted_change: float = float("nan")
    context_p: float = float("nan")


def _optional(layout: StateLayout, v: np.ndarray, flag: str, block: str, value: float) -> None:
    defined = math.isfinite(value)
    layout.set(v, flag, float(defined))
    layout.set(v, block, value if defined else 0.0)


def memory_to_vector(memory: MemoryState) -> np.ndarray:
    """`memory` in `memory_layout(memory.model.dim)`."""
    layout = memory_layout(memory.model.dim)
    v = layout.zeros()
    model_into_vector(v, memory.model)
    layout.set(v, "outcome_id", memory.outcome_id)
    layout.set(v, "updated", float(memory.updated))
    layout.set(v, "defined", float(memory.defined))
    _optional(layout, v, "predicted_defined", "predicted_change", memory.predicted_change)
    _optional(layout, v, "context_p_defined", "context_p", memory.context_p)
    return v


def model_into_vector(v: np.ndarray, m: GaussianAffordanceModel) -> None:
    """Writes the model's blocks of `memory_layout(m.dim)` (count to scatter, the vector's
    first `model_size(m.dim)` entries) into `v` in place; the memory's own blocks stay."""
    defined = math.isfinite(m.change)  # an undefined change is 0 with its flag 0
    # memory_layout's order: count, magnitude, change_defined, change, rejected_updates, data_mean, scatter
    v[:model_size(m.dim)] = np.concatenate((
        (m.count, m.magnitude, float(defined), m.change if defined else 0.0, m.rejected_updates),
        m.data_mean, m.scatter.reshape(-1)))


@functools.lru_cache(maxsize=None)
def model_size(dim: int) -> int:
    """How many leading entries of `memory_layout(dim)` hold the model (count to scatter)."""
    return memory_layout(dim).slice("scatter").stop


def memory_from_vector(vector, dim: int, config: ModelConfig) -> MemoryState:
    """Inverse of `memory_to_vector`, with the model's `config` (the same numbers, bit for bit)."""
    layout = memory_layout(dim)
    v = layout.check(vector)

    def optional(flag: str, block: str) -> float:
        return layout.scalar(v, block) if layout.scalar(v, flag) > 0.5 else float("nan")

    model = GaussianAffordanceModel(dim, config, int(layout.scalar(v, "count")),
                                    np.array(layout.get(v, "data_mean")),
                                    np.array(layout.get(v, "scatter")),
                                    layout.scalar(v, "magnitude"), optional("change_defined", "change"),
                                    int(layout.scalar(v, "rejected_updates")))
    return MemoryState(model, int(layout.scalar(v, "outcome_id")), layout.scalar(v, "updated") > 0.5,
                       layout.scalar(v, "defined") > 0.5, optional("predicted_defined", "predicted_change"),
                       optional("context_p_defined", "context_p"))
