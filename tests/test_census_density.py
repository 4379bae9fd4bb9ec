"""Density models of log(metric) (paper, ``tab:log_likelihood_comparison``, ``fig:histogram``),
the threshold and the bands: the FFT KDE against scipy's exact KDE, model ranking on known
shapes, the table's schema."""

from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pytest
from scipy.stats import gaussian_kde, norm

from dalek_assets.census.density import (
    MODELS,
    KdeFit,
    compare_models,
    scott_bandwidth,
    silverman_bandwidth,
    split,
)
from dalek_assets.census.density_plots import histogram_png
from dalek_assets.census.threshold import BANDS, band_counts, band_labels, census_threshold
from dalek_assets.warehouse.tables import CENSUS_BANDS, CENSUS_DENSITY


def _skewed(n: int, seed: int) -> np.ndarray:
    """log-sinuosity-like: a spike near 0 and a long right tail."""
    rng = np.random.default_rng(seed)
    k = rng.random(n) < 0.7
    return np.where(k, np.abs(rng.normal(0, 0.07, n)), rng.lognormal(0.0, 0.6, n))


def test_bandwidths_follow_scipy():
    v = _skewed(3000, 1)
    for method, ours in (("scott", scott_bandwidth), ("silverman", silverman_bandwidth)):
        h = np.sqrt(gaussian_kde(v, bw_method=method).covariance[0, 0])
        assert ours(v) == pytest.approx(h, rel=1e-12)
    assert silverman_bandwidth(v) / scott_bandwidth(v) == pytest.approx((4 / 3) ** 0.2)


@pytest.mark.parametrize("which", ["scott", "silverman", "fixed"])
def test_fft_kde_matches_scipy_exact(which):
    train = _skewed(2000, 2)
    test = np.r_[_skewed(500, 3), [6.0, 9.0]]  # two far-tail points: the exact-sum path
    h = {"scott": scott_bandwidth(train), "silverman": silverman_bandwidth(train),
         "fixed": 0.1}[which]
    exact = gaussian_kde(train, bw_method=h / np.std(train, ddof=1))
    assert np.sqrt(exact.covariance[0, 0]) == pytest.approx(h, rel=1e-12)
    fit = KdeFit.fit(train, h, min(train.min(), test.min()), max(train.max(), test.max()))
    ours, ref = fit.log_pdf(test), exact.logpdf(test)
    assert np.all(np.isfinite(ours))
    assert np.max(np.abs(ours - ref)) < 2e-4  # densities to 0.02 %
    assert ours.sum() == pytest.approx(ref.sum(), rel=1e-4, abs=0.02)  # held-out log L
    assert ours[-1] == pytest.approx(ref[-1], rel=1e-9)  # 9.0 is > 12 h from every train point


def test_compare_models_table_and_split():
    v = _skewed(5000, 4)
    table, fits = compare_models(v, seed=7)
    assert list(table["model"]) == MODELS == ["KDE (bw = Silverman)", "KDE (bw = Scott)",
                                              "KDE (bw = 0.1)", "Gaussian"]
    pa.Table.from_pandas(table, schema=CENSUS_DENSITY, preserve_index=False)
    assert (table["n_train"] + table["n_test"] == 5000).all() and (table["n_test"] == 1000).all()
    assert table["best"].sum() == 1
    assert table.loc[table["best"], "log_likelihood"].item() == table["log_likelihood"].max()
    tr, te = split(5000, 7, 0.2)
    assert set(tr).isdisjoint(te) and len(tr) + len(te) == 5000
    exact = gaussian_kde(v[tr], bw_method="scott").logpdf(v[te]).sum()
    assert table.loc[1, "log_likelihood"] == pytest.approx(exact, rel=1e-4)
    mu, sd = v[tr].mean(), v[tr].std()
    assert table.loc[3, "log_likelihood"] == pytest.approx(norm(mu, sd).logpdf(v[te]).sum())
    assert np.isnan(table.loc[3, "bandwidth"])
    again, _ = compare_models(v, seed=7)
    other, _ = compare_models(v, seed=8)
    assert again.equals(table)
    assert not np.allclose(other["log_likelihood"], table["log_likelihood"])
    assert set(fits.pdf) == set(MODELS)
    for name in MODELS[:3]:  # each plotted KDE integrates to ≈ 1 over the plot range
        assert np.trapezoid(fits.pdf[name], fits.x) == pytest.approx(1.0, abs=0.01)


def test_fixed_bandwidth_is_absolute():
    v = _skewed(4000, 5)
    t1, _ = compare_models(v, seed=0)
    t10, _ = compare_models(v * 10, seed=0)
    assert t1.loc[2, "bandwidth"] == t10.loc[2, "bandwidth"] == 0.1  # absolute, not × σ
    assert t10.loc[1, "bandwidth"] == pytest.approx(10 * t1.loc[1, "bandwidth"])  # scales
    table, _ = compare_models(v, seed=0, fixed_bandwidth=0.05)
    assert table.loc[2, "bandwidth"] == 0.05


def test_gaussian_sample_gaussian_model_competitive():
    v = np.random.default_rng(6).normal(0.4, 0.3, 20_000)
    table, _ = compare_models(v, seed=1)
    ll = dict(zip(table["model"], table["log_likelihood"], strict=True))
    kde_best = max(ll[m] for m in MODELS[:3])
    # the true model: best of the four (by ≈ 4 nats over 4,000 test points with this seed)
    assert ll["Gaussian"] > kde_best
    assert table.loc[3, "best"]
    assert ll["Gaussian"] > ll["KDE (bw = 0.1)"]  # h = 0.1 oversmooths σ = 0.3


@pytest.mark.parametrize("shape", ["skewed", "bimodal"])
def test_non_gaussian_sample_kde_beats_gaussian(shape):
    rng = np.random.default_rng(9)
    if shape == "skewed":
        v = _skewed(20_000, 10)
    else:
        v = np.r_[rng.normal(0.1, 0.05, 10_000), rng.normal(1.5, 0.2, 10_000)]
    table, _ = compare_models(v, seed=2)
    ll = dict(zip(table["model"], table["log_likelihood"], strict=True))
    n_test = table["n_test"][0]
    for m in MODELS[:3]:  # each KDE beats the Gaussian by > 0.3 nats per test point
        assert ll[m] - ll["Gaussian"] > 0.3 * n_test
    assert not table.loc[3, "best"]


def test_histogram_png_is_a_readable_figure():
    import matplotlib.image as mpimg

    v = _skewed(5000, 11)
    _, fits = compare_models(v, seed=0)
    png = histogram_png(v, fits)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(io.BytesIO(png), format="png")
    assert img.shape[0] >= 400 and img.shape[1] >= 700
    assert img[..., :3].std() > 0.05  # not blank


def test_threshold_percentile_or_fixed():
    v = np.r_[np.linspace(1.0, 5.0, 101), np.nan]
    assert census_threshold(v) == pytest.approx(4.0)  # 75th percentile of 1..5
    assert census_threshold(v, percentile=50) == pytest.approx(3.0)
    assert census_threshold(v, fixed=3.0) == 3.0
    flagged = v[np.isfinite(v)] > census_threshold(v)
    assert flagged.sum() == 25  # strictly above: 4.04 ... 5.0
    with pytest.raises(ValueError):
        census_threshold([np.nan])


def test_bands_edges_and_counts():
    v = np.array([1.0, 1.1, 1.2, 1.2 + 1e-9, 2.0, 3.0, 3.0 + 1e-9, 50.0, 0.9, np.nan])
    labels = band_labels(v)
    assert list(labels) == ["[1.0, 1.2]"] * 3 + ["(1.2, 3.0]"] * 3 + ["> 3.0"] * 2 + [""] * 2
    assert [b.label for b in BANDS] == ["[1.0, 1.2]", "(1.2, 3.0]", "> 3.0"]
    counts = band_counts(v)
    pa.Table.from_pandas(counts, schema=CENSUS_BANDS, preserve_index=False)
    assert list(counts["trajectories"]) == [3, 3, 2]
    assert counts["fraction"].tolist() == pytest.approx([3 / 9, 3 / 9, 2 / 9])  # of finite
    assert counts["hi"].iloc[-1] == np.inf and counts["lo"].tolist() == [1.0, 1.2, 3.0]
