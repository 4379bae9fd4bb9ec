"""The counting experiment and its upper limit (paper, "Likelihood Analysis").

Pure functions: ``LimitInputs`` (the counts and the stated uncertainties) -> ``propagate`` (every
intermediate as the paper names it) -> ``compute_limits`` (hepstats' ``AsymptoticCalculator``
and ``UpperLimit`` on the scipy back end of ``hepstats_adapter``) -> ``LimitResult``.

The propagation, as the paper states it:

- fractional sinuosity uncertainty = (1 - recall) (+) length error in quadrature
  (37 % (+) 50 % = 62 %); the lowered threshold = threshold x (1 - that) (3 x 0.38 = 1.14);
- Delta N_flag: on the paper "~400 %" of N_flag; on the warehouse measured (the count above the
  lowered threshold minus N_flag, ``census/counts.py``);
- alpha = N_s^obs / N_flag, Delta alpha = 0.10 **absolute** (the paper's "10 %": only an absolute
  0.10 gives its 8,763; 10 % of alpha would give 590);
- Delta N_s^obs = N_flag Delta alpha + alpha Delta N_flag (linear, as written);
- N_s = N_s^obs / eps, Delta N_s = Delta N_s^obs / eps + N_s^obs Delta eps / eps^2 (linear, which
  gives the printed 10,999; in quadrature it would be 10,954);
- N_b = (N^obs - N_s^obs) / eps; Delta N_b by the same linear rule is
  Delta N_s^obs / eps + (N^obs - N_s^obs) Delta eps / eps^2 = 167,788. The paper prints 324,668,
  which is that plus N^obs Delta eps / eps^2 (= 2 N_b Delta eps / eps + Delta N_s): as if N^obs
  itself carried a 25 % (Delta eps / eps) uncertainty. Both are computed; ``delta_n_b_rule``
  chooses which enters the likelihood ("paper" for ``paper_inputs()``). It does not change the
  limit of the paper's model (N_b is decoupled there), only that of ``model="poisson"``.

``paper_rounding`` (on for ``paper_inputs()``) rounds as the paper evidently did: the fractional
sinuosity uncertainty to 62 % before the threshold (1.14, not 1.134) and Delta N_s^obs to the
unit (8,763) before it is propagated. The latter is what makes the printed Delta N_s (10,999 =
10,998.75), Delta N_b (324,668 = 324,668.1) and limit (18,271 = 18,271.3) all follow; from the
unrounded 8,763.3 they would be 10,999.1, 324,668.5 and 18,272.0.

The likelihood (``model``):

- ``"gaussian"`` (default; reproduces the paper's 18,271): the unfolded counts are Gaussian
  measurements, L = Gauss(N_s^unf | N_s, Delta N_s) Gauss(N_b^unf | N_b, Delta N_b), the
  paper's "counting experiment where N_b = 627,339 +- 324,668 and N_s = 180 +- 10,999, assuming
  Gaussian uncertainties". Its asymptotic CLs+b limit is N_s + 1.645 Delta N_s exactly.
- ``"poisson"``: hepstats' "Counting experiment example": Poisson(n | N_s + N_b) with
  n = N^obs / eps and Gaussian constraints on N_s and N_b; the Poisson term ties N_s to N_b, so
  Delta N_b enters: 18,261 on the paper's inputs, not 18,271.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from dalek_assets.census import hepstats_adapter as ha

if TYPE_CHECKING:
    from hepstats.hypotests import UpperLimit

__all__ = [
    "LimitInputs", "LimitResult", "Propagation", "compute_limits", "lowered_threshold",
    "paper_inputs", "propagate", "sinuosity_fractional_uncertainty", "with_inputs",
]

#: the paper's printed values (names as it writes them), for the "paper" column
PAPER_PRINTED = {
    "N^obs": 502015, "N_flag": 81873, "N_s^obs": 144, "sinuosity fractional uncertainty": 0.62,
    "lowered threshold": 1.14, "ΔN_flag": 4.0 * 81873, "Δα": 0.10, "ΔN_s^obs": 8763,
    "ε": 0.80, "Δε": 0.20, "N_b": 627339, "ΔN_b": 324668, "N_s": 180, "ΔN_s": 10999,
    "observed limit CLs+b": 18271,
}


@dataclass(frozen=True)
class LimitInputs:
    """The counting experiment's inputs. ``n_flag_err`` (Delta N_flag) measured where known,
    else ``n_flag_err_frac`` x N_flag (the paper's ~400 %). ``alpha_err`` is absolute."""

    n_obs: int
    n_flag: int
    n_s_obs: int
    recall: float = 0.63
    efficiency: float = 0.80
    efficiency_err: float = 0.20
    alpha_err: float = 0.10
    length_err: float = 0.50
    threshold: float = 3.0
    n_flag_err: float | None = None
    n_flag_err_frac: float = 4.0
    delta_n_b_rule: str = "stated"
    paper_rounding: bool = False
    source: str = "warehouse"

    def __post_init__(self):
        if self.delta_n_b_rule not in ("stated", "paper"):
            raise ValueError("delta_n_b_rule is 'stated' or 'paper'")
        if not (self.n_flag > 0 and self.efficiency > 0 and self.n_obs >= self.n_s_obs >= 0):
            raise ValueError(f"need N_flag > 0, eps > 0, N^obs >= N_s^obs >= 0: {self}")


def paper_inputs() -> LimitInputs:
    """The paper's own inputs ("Likelihood Analysis"), rounded as it rounds."""
    return LimitInputs(n_obs=502_015, n_flag=81_873, n_s_obs=144, recall=0.63, efficiency=0.80,
                       efficiency_err=0.20, alpha_err=0.10, length_err=0.50, threshold=3.0,
                       n_flag_err=None, n_flag_err_frac=4.0, delta_n_b_rule="paper",
                       paper_rounding=True, source="paper")


def sinuosity_fractional_uncertainty(recall: float, length_err: float) -> float:
    """Start-to-end distance (1 - recall: a missed point at either end of a straight track)
    (+) path length (``length_err``: a sawtooth), in quadrature (paper: 37 % (+) 50 % = 62 %)."""
    return math.hypot(1.0 - recall, length_err)


def lowered_threshold(threshold: float, frac_err: float) -> float:
    """The threshold that accounts for the sinuosity uncertainty (paper: 3 x (1 - 0.62) = 1.14)."""
    return threshold * (1.0 - frac_err)


@dataclass(frozen=True)
class Propagation:
    """Every intermediate of the propagation (attribute names spell the paper's symbols)."""

    n_obs: float
    n_flag: float
    n_s_obs: float
    recall: float
    sinuosity_frac_err: float
    lowered_threshold: float
    delta_n_flag: float
    delta_n_flag_frac: float
    alpha: float
    delta_alpha: float
    delta_n_s_obs: float
    efficiency: float
    delta_efficiency: float
    n_b: float
    delta_n_b_stated: float
    delta_n_b_paper: float
    delta_n_b: float
    n_s: float
    delta_n_s: float
    delta_n_s_quadrature: float


def propagate(inp: LimitInputs) -> Propagation:
    """The paper's error propagation, step by step (see the module docstring)."""
    frac = sinuosity_fractional_uncertainty(inp.recall, inp.length_err)
    frac_used = round(frac, 2) if inp.paper_rounding else frac
    d_flag = inp.n_flag_err if inp.n_flag_err is not None else inp.n_flag_err_frac * inp.n_flag
    alpha = inp.n_s_obs / inp.n_flag
    d_ns_obs = inp.n_flag * inp.alpha_err + alpha * d_flag
    if inp.paper_rounding:
        d_ns_obs = float(round(d_ns_obs))
    eps, d_eps = inp.efficiency, inp.efficiency_err
    n_b = (inp.n_obs - inp.n_s_obs) / eps
    n_s = inp.n_s_obs / eps
    d_ns = d_ns_obs / eps + inp.n_s_obs * d_eps / eps**2
    d_ns_quad = math.hypot(d_ns_obs / eps, inp.n_s_obs * d_eps / eps**2)
    d_nb_stated = d_ns_obs / eps + (inp.n_obs - inp.n_s_obs) * d_eps / eps**2
    d_nb_paper = d_nb_stated + inp.n_obs * d_eps / eps**2
    return Propagation(
        n_obs=inp.n_obs, n_flag=inp.n_flag, n_s_obs=inp.n_s_obs, recall=inp.recall,
        sinuosity_frac_err=frac, lowered_threshold=lowered_threshold(inp.threshold, frac_used),
        delta_n_flag=d_flag, delta_n_flag_frac=d_flag / inp.n_flag, alpha=alpha,
        delta_alpha=inp.alpha_err, delta_n_s_obs=d_ns_obs, efficiency=eps, delta_efficiency=d_eps,
        n_b=n_b, delta_n_b_stated=d_nb_stated, delta_n_b_paper=d_nb_paper,
        delta_n_b=d_nb_paper if inp.delta_n_b_rule == "paper" else d_nb_stated,
        n_s=n_s, delta_n_s=d_ns, delta_n_s_quadrature=d_ns_quad)


def _upper_limit_test(p: Propagation, model: str, grid: np.ndarray) -> UpperLimit:
    """hepstats' UpperLimit on N_s for the chosen likelihood (see the module docstring)."""
    # lazily: hepstats (with scipy.stats and asdf) is ~1 s of every run worker's start
    from hepstats.hypotests import UpperLimit
    from hepstats.hypotests.calculators import AsymptoticCalculator
    from hepstats.hypotests.parameters import POI, POIarray

    n_s = ha.Parameter("N_s", p.n_s, step=p.delta_n_s)
    n_b = ha.Parameter("N_b", p.n_b, lower=0.0, step=p.delta_n_b)
    if model == "gaussian":
        models = [ha.GaussianMeasurement(n_s, p.delta_n_s, p.n_s),
                  ha.GaussianMeasurement(n_b, p.delta_n_b, p.n_b)]
        data = [ha.CountData(models[0].space, [p.n_s]), ha.CountData(models[1].space, [p.n_b])]
        loss = ha.NLL(models, data)
    elif model == "poisson":
        loss = ha.NLL([ha.CountingModel([n_s, n_b])], [ha.CountData.from_count(p.n_s + p.n_b)],
                      [ha.GaussianConstraint(n_s, p.n_s, p.delta_n_s),
                       ha.GaussianConstraint(n_b, p.n_b, p.delta_n_b)])
    else:
        raise ValueError(f"model is 'gaussian' or 'poisson', not {model!r}")
    calc = AsymptoticCalculator(loss, ha.ScipyMinimizer())
    return UpperLimit(calc, POIarray(n_s, grid), POI(n_s, 0.0))


@dataclass
class LimitResult:
    """The propagation, the limits (``limits["CLs+b"|"CLs"]`` -> observed, expected,
    expected_p1/m1/p2/m2), the p-value scan for fig:brazil and what hepstats' own
    ``upperlimit()`` returned (None with numpy >= 2.4)."""

    inputs: LimitInputs
    propagation: Propagation
    cl: float
    model: str
    limits: dict[str, dict[str, float]]
    scan: dict[str, np.ndarray] = field(repr=False)
    hepstats_upperlimit: dict[str, dict] = field(repr=False)

    def quantities(self) -> list[tuple[str, float, float | None, str]]:
        """(name as the paper writes it, value, uncertainty, note), in the paper's order."""
        p, inp = self.propagation, self.inputs
        rnd = " (paper rounding)" if inp.paper_rounding else ""
        rows = [
            ("N^obs", p.n_obs, None, "reconstructed trajectories"),
            ("N_flag", p.n_flag, p.delta_n_flag, f"flagged above sinuosity {inp.threshold:g}"),
            ("N_s^obs", p.n_s_obs, p.delta_n_s_obs, "ambiguous after review"),
            ("detection recall", p.recall, None, ""),
            ("sinuosity fractional uncertainty", p.sinuosity_frac_err, None,
             f"(1 - recall) (+) {inp.length_err:g} in quadrature"),
            ("lowered threshold", p.lowered_threshold, None,
             f"{inp.threshold:g} x (1 - fractional uncertainty){rnd}"),
            ("ΔN_flag", p.delta_n_flag, None,
             "measured: count above the lowered threshold - N_flag" if inp.n_flag_err is not None
             else f"{inp.n_flag_err_frac:.0%} of N_flag (paper: ~400 %)"),
            ("ΔN_flag / N_flag", p.delta_n_flag_frac, None, ""),
            ("α", p.alpha, p.delta_alpha, "N_s^obs / N_flag"),
            ("Δα", p.delta_alpha, None, "absolute"),
            ("ΔN_s^obs", p.delta_n_s_obs, None, f"N_flag Δα + α ΔN_flag{rnd}"),
            ("ε", p.efficiency, p.delta_efficiency, "overall pipeline efficiency"),
            ("Δε", p.delta_efficiency, None, ""),
            ("N_b", p.n_b, p.delta_n_b, f"(N^obs - N_s^obs) / ε; ΔN_b by the {inp.delta_n_b_rule}"
             " rule"),
            ("ΔN_b (stated formula)", p.delta_n_b_stated, None,
             "ΔN_s^obs/ε + (N^obs - N_s^obs) Δε/ε²"),
            ("ΔN_b (paper's printed value)", p.delta_n_b_paper, None,
             "ΔN_s^obs/ε + N^obs Δε/ε² + (N^obs - N_s^obs) Δε/ε² = 2 N_b Δε/ε + ΔN_s"),
            ("ΔN_b", p.delta_n_b, None, f"{inp.delta_n_b_rule} rule, used in the likelihood"),
            ("N_s", p.n_s, p.delta_n_s, "N_s^obs / ε"),
            ("ΔN_s", p.delta_n_s, None, "ΔN_s^obs/ε + N_s^obs Δε/ε² (linear)"),
            ("ΔN_s (quadrature)", p.delta_n_s_quadrature, None, "for comparison; not used"),
        ]
        pct = f"{self.cl:.0%} CL"
        for method, lim in self.limits.items():
            rows.append((f"observed limit {method}", lim["observed"], None,
                         f"{pct}, asymptotic, {self.model} model"))
            for key, label in (("expected", "expected limit"),
                               ("expected_p1", "expected limit +1σ"),
                               ("expected_m1", "expected limit -1σ"),
                               ("expected_p2", "expected limit +2σ"),
                               ("expected_m2", "expected limit -2σ")):
                note = "" if math.isfinite(lim[key]) else "p < α at every N_s >= 0: no limit"
                rows.append((f"{label} {method}", lim[key], None, note))
        return rows

    def rows(self) -> pd.DataFrame:
        """The OUTLIER_LIMIT table: name, value, uncertainty, note. A band without a limit
        (value nan: the CLs+b -2 sigma one) is left out: the table holds finite values only."""
        q = [r for r in self.quantities() if math.isfinite(r[1])]
        return pd.DataFrame({
            "name": [r[0] for r in q],
            "value": np.array([r[1] for r in q], dtype="float64"),
            "uncertainty": np.array([np.nan if r[2] is None else r[2] for r in q],
                                    dtype="float64"),
            "note": [r[3] for r in q],
        })

    def to_dict(self) -> dict:
        return {"inputs": asdict(self.inputs), "cl": self.cl, "model": self.model,
                "propagation": asdict(self.propagation), "limits": self.limits,
                "quantities": [{"name": n, "value": v, "uncertainty": u, "note": t,
                                "paper": PAPER_PRINTED.get(n)
                                if self.inputs.source == "paper" and (
                                    not n.startswith("observed limit")
                                    or math.isclose(self.cl, 0.95)) else None}
                               for n, v, u, t in self.quantities()]}


def compute_limits(inputs: LimitInputs, cl: float = 0.95, model: str = "gaussian",
                   npoints: int = 61) -> LimitResult:
    """Propagate, then the asymptotic upper limits on N_s (CLs+b and CLs, observed and
    expected) with hepstats; the scan spans N_s in [0, N_s + 6 ΔN_s]."""
    if not 0 < cl < 1:
        raise ValueError("cl is in (0, 1)")
    p = propagate(inputs)
    alpha = 1.0 - cl
    grid = np.linspace(0.0, max(p.n_s, 0.0) + 6.0 * p.delta_n_s, npoints)
    ul = _upper_limit_test(p, model, grid)
    limits, scan, raw = {}, {"N_s": grid}, {}
    for method, cls in (("CLs+b", False), ("CLs", True)):
        limits[method] = ha.upper_limits(ul, alpha=alpha, CLs=cls)
        pv = ul.pvalues(CLs=cls)
        scan[f"observed {method}"] = pv["cls" if cls else "clsb"]
        for key in ha.BANDS:
            scan[f"{key} {method}"] = pv[key]
        raw[method] = ha.hepstats_upperlimit(ul, alpha=alpha, CLs=cls)
    return LimitResult(inputs=inputs, propagation=p, cl=cl, model=model, limits=limits,
                       scan=scan, hepstats_upperlimit=raw)


def with_inputs(inputs: LimitInputs, **changes) -> LimitInputs:
    """A copy of ``inputs`` with some fields changed (frozen dataclass)."""
    return replace(inputs, **changes)
