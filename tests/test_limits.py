"""The counting experiment and its upper limit (paper, "Likelihood Analysis"): the paper's
numbers, hepstats on the scipy adapter against closed forms, the numpy >= 2.4 None, the CLI."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
from hepstats.hypotests import UpperLimit
from hepstats.hypotests.calculators import AsymptoticCalculator
from hepstats.hypotests.parameters import POI, POIarray
from scipy import optimize
from scipy.stats import norm

from dalek_assets.census import hepstats_adapter as ha
from dalek_assets.census import limits_cli
from dalek_assets.census.brazil import brazil_png
from dalek_assets.census.limits import (
    LimitInputs,
    compute_limits,
    lowered_threshold,
    paper_inputs,
    propagate,
    sinuosity_fractional_uncertainty,
    with_inputs,
)
from dalek_assets.warehouse.tables import OUTLIER_LIMIT

Z95 = norm.ppf(0.95)


@pytest.fixture(scope="module")
def paper_result():
    return compute_limits(paper_inputs())


def test_paper_propagation_every_intermediate():
    p = propagate(paper_inputs())
    assert round(sinuosity_fractional_uncertainty(0.63, 0.50), 2) == 0.62  # 37 % (+) 50 %
    assert p.lowered_threshold == pytest.approx(1.14)  # 3 x (1 - 0.62)
    assert lowered_threshold(3.0, p.sinuosity_frac_err) == pytest.approx(1.134, abs=1e-3)
    assert p.delta_n_flag == 4 * 81_873 and p.delta_n_flag_frac == 4.0  # "~400 %"
    assert p.alpha == 144 / 81_873 and p.delta_alpha == 0.10  # absolute
    assert p.delta_n_s_obs == 8763  # 81,873 x 0.1 + (144/81,873) x 327,492 = 8,187.3 + 576
    assert round(p.n_b) == 627_339 and p.n_b == 501_871 / 0.8
    assert p.n_s == 180
    assert p.delta_n_s == 8763 / 0.8 + 144 * 0.2 / 0.64 == 10_998.75  # linear
    assert round(p.delta_n_s) == 10_999
    assert round(p.delta_n_s_quadrature) == 10_954  # not what the paper printed
    # Delta N_b: the printed 324,668 is not the stated rule applied to N_b ...
    assert p.delta_n_b_stated == pytest.approx(8763 / 0.8 + 501_871 * 0.2 / 0.64)
    assert round(p.delta_n_b_stated) == 167_788
    # ... it is that plus N^obs Delta eps / eps^2 = 2 N_b Delta eps / eps + Delta N_s
    assert p.delta_n_b_paper == pytest.approx(2 * p.n_b * 0.25 + p.delta_n_s)
    assert round(p.delta_n_b_paper) == 324_668 and p.delta_n_b == p.delta_n_b_paper


def test_unrounded_propagation_and_where_rounding_shows():
    p = propagate(with_inputs(paper_inputs(), paper_rounding=False))
    assert p.delta_n_s_obs == pytest.approx(8763.3)
    assert p.delta_n_s == pytest.approx(10_999.125)
    assert p.lowered_threshold == pytest.approx(3 * (1 - math.hypot(0.37, 0.5)))
    r = compute_limits(with_inputs(paper_inputs(), paper_rounding=False))
    assert round(r.limits["CLs+b"]["observed"]) == 18_272  # the paper's 18,271 needs 8,763


def test_paper_limit_to_the_unit(paper_result):
    lim = paper_result.limits["CLs+b"]
    assert round(lim["observed"]) == 18_271
    assert lim["observed"] == pytest.approx(180 + Z95 * 10_998.75, abs=1e-3)
    assert lim["expected"] == pytest.approx(Z95 * 10_998.75, abs=1e-3)  # Asimov N_s = 0
    assert lim["expected_p1"] == pytest.approx((Z95 + 1) * 10_998.75, abs=1e-3)
    assert lim["expected_m1"] == pytest.approx((Z95 - 1) * 10_998.75, abs=1e-3)
    assert math.isnan(lim["expected_m2"])  # CLs+b: p < 0.05 at every N_s >= 0


def test_cls_limits_not_below_clsb(paper_result):
    for key, clsb in paper_result.limits["CLs+b"].items():
        cls = paper_result.limits["CLs"][key]
        assert math.isfinite(cls)
        if math.isfinite(clsb):
            assert cls >= clsb - 1e-6, key


def test_poisson_model_ties_n_s_to_n_b():
    """hepstats' counting example with the paper's numbers: the Poisson term lets N_b absorb
    part of N_s, so Delta N_b enters and the limit is 18,261, not the printed 18,271."""
    r = compute_limits(paper_inputs(), model="poisson")
    sigma = 1 / math.sqrt(1 / 10_998.75**2 + 1 / 324_668.125**2)
    assert r.limits["CLs+b"]["observed"] == pytest.approx(180 + Z95 * sigma, abs=0.5)
    assert round(r.limits["CLs+b"]["observed"]) == 18_261


def _counting_test(n, b, grid):
    s = ha.Parameter("s", max(n - b, 0.1), lower=-b + 1e-9, step=1.0)
    bkg = ha.Parameter("b", b, floating=False)
    loss = ha.NLL([ha.CountingModel([s, bkg])], [ha.CountData.from_count(n)])
    calc = AsymptoticCalculator(loss, ha.ScipyMinimizer())
    return UpperLimit(calc, POIarray(s, grid), POI(s, 0.0))


def test_adapter_poisson_counting_without_systematics():
    """n = 10 on a known b = 3: the asymptotic CLs+b limit solves sqrt(q_s) = z_0.95 with
    q_s = 2 (s + b - n - n ln((s + b) / n)); the median expected one, the same with n = b."""
    n, b = 10.0, 3.0
    ul = _counting_test(n, b, np.linspace(0, 30, 31))
    lim = ha.upper_limits(ul, alpha=0.05, CLs=False)

    def q(s, count):
        return 2 * (s + b - count - count * math.log((s + b) / count))

    obs = optimize.brentq(lambda s: q(s, n) - Z95**2, n - b, 100)
    exp = optimize.brentq(lambda s: q(s, b) - Z95**2, 0, 100)
    assert lim["observed"] == pytest.approx(obs, rel=1e-6)
    assert lim["expected"] == pytest.approx(exp, rel=1e-6)
    cls = ha.upper_limits(ul, alpha=0.05, CLs=True)
    assert cls["observed"] > lim["observed"]


def test_adapter_gaussian_measurement_closed_form():
    x, sigma = 40.0, 25.0
    mu = ha.Parameter("mu", x, step=sigma)
    model = ha.GaussianMeasurement(mu, sigma, x)
    loss = ha.NLL([model], [ha.CountData(model.space, [x])])
    ul = UpperLimit(AsymptoticCalculator(loss, ha.ScipyMinimizer()),
                    POIarray(mu, np.linspace(0, 200, 41)), POI(mu, 0.0))
    lim = ha.upper_limits(ul, alpha=0.05, CLs=False)
    assert lim["observed"] == pytest.approx(x + Z95 * sigma, abs=1e-4)
    assert lim["expected_p2"] == pytest.approx((Z95 + 2) * sigma, abs=1e-4)
    # CLs: (1 - Phi((mu - x)/sigma)) / Phi(x/sigma) = 0.05
    cls = optimize.brentq(lambda m: norm.sf((m - x) / sigma) / norm.cdf(x / sigma) - 0.05, x, 500)
    assert ha.upper_limits(ul, alpha=0.05, CLs=True)["observed"] == pytest.approx(cls, abs=1e-4)


def test_hepstats_upperlimit_none_with_numpy_2_4_is_handled(paper_result):
    raw = paper_result.hepstats_upperlimit["CLs+b"]
    ours = paper_result.limits["CLs+b"]["observed"]
    major, minor = (int(v) for v in np.__version__.split(".")[:2])
    if (major, minor) >= (2, 4):
        with pytest.raises(TypeError):
            float(np.array([1.0]))  # what hepstats does with sproot's one-element array
        assert raw["observed"] is None  # hepstats catches the TypeError: silently None
    else:
        assert raw["observed"] == pytest.approx(ours, abs=2.0)  # its spline on the scan
    assert round(ours) == 18_271


def test_rows_match_outlier_limit_schema(paper_result):
    df = paper_result.rows()
    assert list(df.columns) == OUTLIER_LIMIT.names
    assert df["value"].dtype == np.float64 and df["uncertainty"].dtype == np.float64
    named = dict(zip(df["name"], df["value"], strict=True))
    for name in ("N^obs", "N_flag", "N_s^obs", "α", "Δα", "ΔN_flag", "ΔN_s^obs", "ε", "N_b",
                 "ΔN_b", "N_s", "ΔN_s", "observed limit CLs+b", "expected limit CLs+b",
                 "observed limit CLs", "expected limit CLs"):
        assert name in named, name
    assert round(named["observed limit CLs+b"]) == 18_271
    assert np.isfinite(df["value"]).all() and "expected limit -2σ CLs+b" not in named


def test_measured_delta_n_flag_and_stated_rule():
    inp = LimitInputs(n_obs=1000, n_flag=100, n_s_obs=5, n_flag_err=60)
    p = propagate(inp)
    assert p.delta_n_flag == 60 and p.delta_n_flag_frac == 0.6
    assert p.delta_n_s_obs == pytest.approx(100 * 0.1 + 0.05 * 60)
    assert p.delta_n_b == p.delta_n_b_stated
    r = compute_limits(inp)
    assert r.limits["CLs+b"]["observed"] == pytest.approx(p.n_s + Z95 * p.delta_n_s, abs=1e-3)
    with pytest.raises(ValueError):
        LimitInputs(n_obs=10, n_flag=0, n_s_obs=0)


def test_brazil_png(paper_result):
    png = brazil_png(paper_result)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def _args(*argv):
    parser = argparse.ArgumentParser()
    limits_cli.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_cli_paper_text(capsys, tmp_path):
    fig = tmp_path / "brazil.png"
    assert limits_cli.run(_args("--paper", "--brazil", str(fig))) == 0
    out = capsys.readouterr().out
    for text in ("ΔN_s^obs", "N_b", "ΔN_b", "ΔN_s", "α", "Δα", "ε",
                 "observed limit CLs+b", "18,271.33", "324,668", "10,998.75", "8,763"):
        assert text in out, text
    assert fig.read_bytes()[:4] == b"\x89PNG"


def test_cli_paper_json(capsys):
    assert limits_cli.run(_args("--paper", "--json")) == 0
    out = json.loads(capsys.readouterr().out)
    assert round(out["limits"]["CLs+b"]["observed"]) == 18_271
    assert out["limits"]["CLs+b"]["expected_m2"] is None
    q = {d["name"]: d for d in out["quantities"]}
    assert q["ΔN_s^obs"]["value"] == 8763 and q["ΔN_s^obs"]["paper"] == 8763
    assert round(q["ΔN_b"]["value"]) == q["ΔN_b"]["paper"] == 324_668


def test_cli_paper_limit_not_compared_at_another_cl(capsys):
    """The paper's 18,271 is a 95 % CL limit: at --cl 0.9 it is not shown as "the paper"."""
    assert limits_cli.run(_args("--paper", "--json", "--cl", "0.9")) == 0
    q = {d["name"]: d for d in json.loads(capsys.readouterr().out)["quantities"]}
    assert q["observed limit CLs+b"]["paper"] is None
    assert q["observed limit CLs+b"]["value"] == pytest.approx(180 + norm.ppf(0.9) * 10_998.75,
                                                               abs=1e-3)
    assert q["N_b"]["paper"] == 627_339
