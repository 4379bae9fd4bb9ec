"""The aerial census and its outlier search (paper, "Unimodal Aerial Census").

A chain any outlier search reuses by swapping one function (the metric):

* :mod:`.census` / :mod:`.smoothing` / :mod:`.metrics`: per trajectory, the filters (>= 4 points,
  treeline points removed), cubic-spline smoothing and the outlier metric (sinuosity);
* :mod:`.density` / :mod:`.density_plots` / :mod:`.threshold`: density models of log(metric)
  compared on held-out data, the threshold and the paper's bands;
* :mod:`.review` / :mod:`.review_images` / :mod:`.review_cli`: the review queue and its labels;
* :mod:`.counts` / :mod:`.limits` / :mod:`.hepstats_adapter` / :mod:`.brazil`: the counting
  experiment and its upper limit with hepstats (on a scipy adapter, no zfit).
"""
