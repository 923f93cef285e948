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
import math
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dexter_drake.atomic_io import write_json
from dexter_drake.bounded_parse import parse_json
from dexter_drake.errors import ConfigError, read_input_text
from dexter_drake.scenario import Exploration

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
    n = count + 1
    with np.errstate(over="ignore", invalid="ignore"):
        delta = x - mean
        new_mean = mean + delta / n
        new_scatter = scatter + np.outer(delta, x - new_mean)
        new_scatter = 0.5 * (new_scatter + new_scatter.T)
    if not (np.all(np.isfinite(new_mean)) and np.all(np.isfinite(new_scatter))):
        return None
    return n, new_mean, new_scatter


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
        n = self.count
        if self.config.prior == "pseudo":
            w = self.config.prior_weight
            m = self.data_mean
            c = (w * np.eye(self.dim) + self.scatter + (w * n / (w + n)) * np.outer(m, m)) / (w + n)
        elif n < 2:
            c = np.eye(self.dim)
        else:
            c = self.scatter / (n - 1)
        return 0.5 * (c + c.T)

    def scale(self, features: Sequence[float]) -> np.ndarray:
        """Features in model units (divided by `config.feature_scale`)."""
        f = np.asarray(features, dtype=float).reshape(-1)
        if f.shape[0] != self.dim:
            raise ValueError(f"expected {self.dim} features, got {f.shape[0]}")
        return f / np.asarray(self.config.feature_scale) if self.config.feature_scale else f

    # -- learning ---------------------------------------------------------
    def update(self, features: Sequence[float]) -> float:
        """Folds in one successful execution's features; returns Sigma-dot.

        An update whose result would not be finite (e.g. a feature that overflows
        its scale) is rejected: counted in `rejected_updates`, warned about once,
        and the model is left as it was (Sigma-dot 0).

        Raises:
            ValueError: on a wrong size or a non-finite feature (NaN never enters).
        """
        raw = np.asarray(features, dtype=float).reshape(-1)
        if not np.all(np.isfinite(raw)):
            raise ValueError(f"non-finite features {raw}")
        with np.errstate(over="ignore"):
            x = self.scale(raw)
        folded = fold_in(self.count, self.data_mean, self.scatter, x) if np.all(np.isfinite(x)) else None
        if folded is not None:
            trial = GaussianAffordanceModel(self.dim, self.config, *folded)
            if math.isfinite(trial.magnitude) and math.isfinite(trial.magnitude - self.magnitude):
                self.change = trial.magnitude - self.magnitude
                self.count, self.data_mean, self.scatter = folded
                self.magnitude = trial.magnitude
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
        x = np.asarray(features, dtype=float).reshape(-1)
        if x.shape[0] != self.dim or not np.all(np.isfinite(x)) or self.count < 2:
            return float("nan")
        from scipy.special import chdtrc  # the chi-square survival function, as a fast ufunc

        r = self.scale(x) - self.mean()
        c = self.covariance() + regulariser * np.eye(self.dim)
        d2 = float(r @ np.linalg.solve(c, r))
        return float(chdtrc(self.dim, d2))

    def copy(self) -> "GaussianAffordanceModel":
        return GaussianAffordanceModel(self.dim, self.config, self.count, self.data_mean.copy(),
                                       self.scatter.copy(), self.magnitude, self.change, self.rejected_updates)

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
