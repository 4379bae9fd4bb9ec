"""A small scipy back end for hepstats' hypothesis tests (paper, "Likelihood Analysis").

hepstats' calculators accept any objects that implement its fitting interface
(``hepstats/utils/fit/api_check.py``): parameters (``value``, ``set_value``, ``floating``), data
(``nevents``, ``weights``, ``set_weights``, ``space``), a model (``get_params``, ``pdf``,
``integrate``, ``sample``, ``space``, ``get_yield``), a loss (``model``, ``data``, ``get_params``,
``constraints``, ``create_new``) and a minimizer (``minimize``). zfit is the reference back end but
brings TensorFlow; this module is the few classes a counting experiment needs, on scipy.

The counting experiment is an *extended* model with a flat shape on a dummy observable: its only
information is the total yield, so the extended NLL is the Poisson term ``nu - n ln nu`` (written
as the Poisson deviance, zero at ``nu = n``, so that the minimizer works on numbers of order one
rather than of order ``n ln n``). hepstats' Asimov dataset for an extended model is then exactly
the expected count (its histogram of ``ext_pdf`` over the flat shape sums to ``nu``), which is the
Asimov dataset of Cowan et al. (2011). hepstats' own counting example uses a non-extended Poisson
pdf of the count instead; the observed likelihood is the same up to a constant.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

#: hepstats' names of the expected limits -> the shift in sigma of the background-only
#: Asimov test statistic (UpperLimit.pvalues: "expected_p1" is nsigma = +1, the upper band)
BANDS = {"expected": 0.0, "expected_p1": 1.0, "expected_m1": -1.0, "expected_p2": 2.0,
         "expected_m2": -2.0}

__all__ = [
    "BANDS", "CountData", "CountingModel", "FitResult", "GaussianConstraint",
    "GaussianMeasurement", "NLL", "Parameter", "ScipyMinimizer", "Space", "hepstats_upperlimit",
    "upper_limits",
]


class _Restore:
    """What ``Parameter.set_value`` returns: the value is already set; used as a context manager
    (as hepstats does), it puts the old value back on exit."""

    def __init__(self, param: Parameter, old: float):
        self._param, self._old = param, old

    def __enter__(self):
        return self._param

    def __exit__(self, *exc):
        self._param._value = self._old
        return False


class Parameter:
    """A named real parameter with optional bounds; ``step`` is its natural scale (the
    minimizer works in units of it)."""

    def __init__(self, name: str, value: float, lower: float | None = None,
                 upper: float | None = None, step: float | None = None, floating: bool = True):
        self.name = name
        self._value = float(value)
        self.lower, self.upper = lower, upper
        self.step = float(step) if step else max(abs(float(value)), 1.0) * 0.01
        self.floating = floating

    def value(self) -> float:
        return self._value

    def set_value(self, value) -> _Restore:
        old = self._value
        self._value = float(np.asarray(value, dtype=float).reshape(-1)[0])
        return _Restore(self, old)

    def __float__(self) -> float:
        return self._value

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self._value, dtype=dtype)

    def __repr__(self) -> str:
        return f"Parameter({self.name!r}, {self._value!r}, floating={self.floating})"


class Space:
    """A one-dimensional observable interval (the dummy observable of a counting model)."""

    def __init__(self, name: str = "n", limits: tuple[float, float] = (0.0, 1.0)):
        self.obs = (name,)
        self.limit1d = (float(limits[0]), float(limits[1]))
        self.n_obs = 1

    def area(self) -> float:
        return self.limit1d[1] - self.limit1d[0]


class CountData:
    """Weighted points on a ``Space``; a counting experiment's data is one point of weight n."""

    def __init__(self, space: Space, array, weights=None):
        self.space = space
        self.obs = space.obs
        self.array = np.asarray(array, dtype=float).reshape(-1)
        self.weights = None if weights is None else np.asarray(weights, dtype=float).reshape(-1)

    @classmethod
    def from_count(cls, n: float, space: Space | None = None) -> CountData:
        space = space or Space()
        return cls(space, [sum(space.limit1d) / 2], [float(n)])

    @classmethod
    def from_numpy(cls, obs, array, weights=None) -> CountData:
        return cls(obs, array, weights)

    @property
    def nevents(self) -> float:
        return float(self.weights.sum()) if self.weights is not None else float(self.array.size)

    n_events = nevents

    def set_weights(self, weights) -> None:
        self.weights = None if weights is None else np.asarray(weights, dtype=float).reshape(-1)

    def with_weights(self, weights) -> CountData:
        return CountData(self.space, self.array, weights)


class CountingModel:
    """Extended model whose expected count is the sum of its yield parameters (flat shape)."""

    is_extended = True

    def __init__(self, yields: Sequence[Parameter], space: Space | None = None):
        self.yields = list(yields)
        self.space = space or Space()

    def get_params(self, floating: bool | None = None) -> list[Parameter]:
        return [p for p in self.yields if floating is None or p.floating == floating]

    def get_yield(self) -> float:
        return float(sum(p.value() for p in self.yields))

    def pdf(self, x) -> np.ndarray:
        return np.full(np.shape(x), 1.0 / self.space.area())

    def ext_pdf(self, x) -> np.ndarray:
        return self.pdf(x) * self.get_yield()

    def integrate(self, limits=None) -> float:
        lo, hi = limits if limits is not None else self.space.limit1d
        return (hi - lo) / self.space.area()

    def sample(self, n=None, seed: int = 0) -> CountData:
        """A Poisson count (a toy) at the current parameter values, seeded."""
        rng = np.random.default_rng(seed)
        count = rng.poisson(self.get_yield()) if n is None else n
        return CountData.from_count(count, self.space)


class GaussianMeasurement:
    """A measured value ``x ~ Gauss(mean, sigma)`` (not extended): an unfolded count with a
    Gaussian uncertainty. Its space spans ``width`` sigma beyond both ``centre`` (the measured
    value) and ``include`` (the background-only value), so that hepstats' Asimov dataset (the pdf
    on 100 bins of <= 0.5 sigma) has the Gaussian's mean and variance to ~1e-12."""

    is_extended = False

    def __init__(self, mean: Parameter, sigma: float, centre: float, width: float = 20.0,
                 include: float = 0.0):
        if not sigma > 0:
            raise ValueError(f"measurement of {mean.name}: sigma must be > 0")
        self.mean, self.sigma = mean, float(sigma)
        lo, hi = min(centre, include), max(centre, include)
        self.space = Space(f"{mean.name}_measured",
                           (lo - width * self.sigma, hi + width * self.sigma))

    def get_params(self, floating: bool | None = None) -> list[Parameter]:
        p = self.mean
        return [p] if floating is None or p.floating == floating else []

    def get_yield(self):
        return None

    def log_pdf(self, x) -> np.ndarray:
        z = (np.asarray(x, dtype=float) - self.mean.value()) / self.sigma
        return -0.5 * z * z - math.log(self.sigma * math.sqrt(2 * math.pi))

    def pdf(self, x) -> np.ndarray:
        return np.exp(self.log_pdf(x))

    def integrate(self, limits=None) -> float:
        from scipy.stats import norm

        lo, hi = limits if limits is not None else self.space.limit1d
        m, s = self.mean.value(), self.sigma
        return float(norm.cdf(hi, m, s) - norm.cdf(lo, m, s))

    def sample(self, n: int = 1, seed: int = 0) -> CountData:
        rng = np.random.default_rng(seed)
        return CountData(self.space, rng.normal(self.mean.value(), self.sigma, n))


class GaussianConstraint:
    """``-ln Gauss(observation | param, uncertainty)`` up to a constant."""

    def __init__(self, param: Parameter, observation: float, uncertainty: float):
        if not uncertainty > 0:
            raise ValueError(f"constraint on {param.name}: uncertainty must be > 0")
        self.param, self.uncertainty = param, float(uncertainty)
        self.observation = float(observation)

    def get_params(self) -> list[Parameter]:
        return [self.param]

    def value(self) -> float:
        return 0.5 * ((self.param.value() - self.observation) / self.uncertainty) ** 2


def _poisson_deviance(n: float, nu: float) -> float:
    """``nu - n ln nu`` minus its value at ``nu = n`` (half the Poisson deviance)."""
    if nu <= 0:
        return math.inf if n > 0 or nu < 0 else 0.0
    return nu - n - (n * math.log(nu / n) if n > 0 else 0.0)


class NLL:
    """Negative log-likelihood of models on data plus Gaussian constraints: for an extended
    model the Poisson term of the total weight (its shape is flat, so it carries nothing else),
    for a non-extended one ``-sum(w ln pdf(x))``."""

    def __init__(self, model, data, constraints: Iterable[GaussianConstraint] = ()):
        self.model = list(model) if isinstance(model, list | tuple) else [model]
        self.data = list(data) if isinstance(data, list | tuple) else [data]
        if len(self.model) != len(self.data):
            raise ValueError("one dataset per model")
        self.constraints = list(constraints)
        self.fit_range = [m.space for m in self.model]
        self.errordef = 0.5

    def get_params(self, floating: bool | None = True) -> list[Parameter]:
        """The parameters, the models' first (hepstats zips them with a fit result's values);
        only the floating ones by default, as zfit does."""
        seen: list[Parameter] = []
        for p in [*(q for m in self.model for q in m.get_params()),
                  *(q for c in self.constraints for q in c.get_params())]:
            if all(p is not s for s in seen):
                seen.append(p)
        return [p for p in seen if floating is None or p.floating == floating]

    def value(self) -> float:
        nll = 0.0
        for m, d in zip(self.model, self.data, strict=True):
            if m.is_extended:
                nll += _poisson_deviance(d.nevents, m.get_yield())
            else:
                w = d.weights if d.weights is not None else np.ones(d.array.size)
                logp = m.log_pdf(d.array) if hasattr(m, "log_pdf") else np.log(m.pdf(d.array))
                nll -= float(np.sum(w * logp))
        return float(nll + sum(c.value() for c in self.constraints))

    def __call__(self, *_) -> float:
        return self.value()

    def create_new(self, model=None, data=None, constraints=None) -> NLL:
        return NLL(self.model if model is None else model, self.data if data is None else data,
                   self.constraints if constraints is None else constraints)

    def add_constraints(self, constraints) -> None:
        self.constraints += list(constraints)


@dataclass
class FitResult:
    """What ``ScipyMinimizer.minimize`` returns: ``params`` maps every parameter of the loss
    (fixed ones too) to ``{"value": v}``; iterating gives the values in the loss's order."""

    loss: NLL
    params: dict
    fmin: float
    valid: bool
    message: str = ""
    covariance: np.ndarray | None = field(default=None, repr=False)

    def __iter__(self):
        return iter([v["value"] for v in self.params.values()])


class ScipyMinimizer:
    """Minimizes a loss over its floating parameters with scipy, each scaled by its ``step``.

    L-BFGS-B (bounds respected) then a Nelder-Mead polish from its optimum: the profile likelihood
    needs the minimum to ~1e-8 in the NLL for limits to the unit."""

    def __init__(self, tol: float = 1e-12, verbosity: int = 0):
        self.tol = tol
        self.verbosity = verbosity

    def minimize(self, loss, params=None) -> FitResult:
        allp = loss.get_params(floating=None)
        free = [p for p in (params or allp) if p.floating]
        start = [p.value() for p in free]
        if not free:
            return FitResult(loss, {p: {"value": p.value()} for p in allp}, loss.value(), True)
        x0 = np.array(start)
        scale = np.array([p.step for p in free])

        def f(z):
            for p, v in zip(free, x0 + z * scale, strict=True):
                p._value = float(v)
            return loss.value()

        bounds = [((p.lower - x) / s if p.lower is not None else None,
                   (p.upper - x) / s if p.upper is not None else None)
                  for p, x, s in zip(free, x0, scale, strict=True)]
        from scipy import optimize  # lazily (start-up cost)
        res = optimize.minimize(f, np.zeros(len(free)), method="L-BFGS-B", bounds=bounds,
                                options={"ftol": self.tol, "gtol": 1e-10, "maxiter": 2000})
        polish = optimize.minimize(f, res.x, method="Nelder-Mead", bounds=bounds,
                                   options={"xatol": 1e-9, "fatol": self.tol, "maxiter": 4000})
        best = polish if polish.fun <= res.fun else res
        fmin, valid, msg = float(f(best.x)), bool(np.isfinite(best.fun)), str(res.message)
        return FitResult(loss, {p: {"value": p.value()} for p in allp}, fmin, valid, msg)


def hepstats_upperlimit(ul, alpha: float = 0.05, CLs: bool = True) -> dict:
    """``UpperLimit.upperlimit()`` as hepstats computes it. With numpy >= 2.4 its values are
    None: it calls ``float()`` on the one-element array ``sproot`` returns, numpy 2.4 raises
    TypeError for that, and hepstats catches TypeError as "no root". Kept to show it."""
    return ul.upperlimit(alpha=alpha, CLs=CLs, printlevel=0)


def _crossing(f, start: float, step: float, alpha: float, hi_limit: float) -> float:
    """The POI where the decreasing p-value ``f`` crosses ``alpha``, searched upwards from
    ``start`` in ``step``s (nan when it is below alpha at ``start`` or never reaches it)."""
    lo, flo = start, f(start) - alpha
    if flo <= 0:
        return math.nan
    x = lo
    while x < hi_limit:
        x = lo + step
        fx = f(x) - alpha
        if fx <= 0:
            from scipy import optimize  # lazily (start-up cost)
            return float(optimize.brentq(lambda v: f(v) - alpha, lo, x, xtol=1e-6, rtol=1e-12))
        lo = x
    return math.nan


def upper_limits(ul, alpha: float = 0.05, CLs: bool = True, step: float | None = None) -> dict:
    """The observed and expected (median, +-1 sigma, +-2 sigma) upper limits of ``ul``'s POI.

    What ``UpperLimit.upperlimit`` returns, without its spline over the scan (whose root it
    loses with numpy >= 2.4, and which is only as good as the grid): each crossing of
    ``alpha`` is bracketed on the scan and solved with Brent's method on hepstats' own p-values
    (``calculator.pvalue`` / ``calculator.expected_pvalue``) at single POI values. The observed
    curve is searched from the best fit up (below it q = 0), as hepstats does; a band whose
    p-value is below ``alpha`` already at the scan's first value (the CLs+b -2 sigma band of a
    Gaussian measurement) is nan.
    """
    from hepstats.hypotests.parameters import POIarray  # lazily, as in limits.py

    calc, poialt, qtilde = ul.calculator, ul.poialt, ul.qtilde
    param = ul.poinull.parameter
    grid = ul.poinull.values
    step = step or float(np.median(np.diff(grid)))
    top = grid[-1] + 50 * step

    def observed(x: float) -> float:
        pnull, palt = calc.pvalue(POIarray(param, [x]), poialt=poialt, qtilde=qtilde,
                                  onesided=True)
        return float(pnull[0] / palt[0]) if CLs else float(pnull[0])

    def expected(ns: float):
        def f(x: float) -> float:
            return float(calc.expected_pvalue(POIarray(param, [x]), poialt, nsigma=[ns],
                                              CLs=CLs, qtilde=qtilde, onesided=True)[0][0])
        return f

    bestfit = float(calc.bestfit.params[param]["value"])
    out = {"observed": _crossing(observed, max(bestfit, grid[0]), step, alpha, top)}
    for key, ns in BANDS.items():
        out[key] = _crossing(expected(ns), grid[0], step, alpha, top)
    return out
