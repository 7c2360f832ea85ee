"""Scoring disparity: the metric functions, scoring a model on a data set, pictures of disparity.

- :mod:`.metrics`   — EPE, D1-all, bad-N, RMS and their aggregation over images or pixels;
- :mod:`.scoring`   — :func:`evaluate`: a model over a data set, scored as its benchmark scores it;
- :mod:`.visualize` — turbo-coloured disparity PNGs.
"""

from .metrics import MetricAccumulator, StereoMetrics, bad, d1_all, epe, rms, stereo_metrics
from .scoring import EvaluationResult, evaluate, format_results
from .visualize import colorize_disparity, write_png

__all__ = [
    "EvaluationResult", "MetricAccumulator", "StereoMetrics", "bad", "colorize_disparity", "d1_all", "epe",
    "evaluate", "format_results", "rms", "stereo_metrics", "write_png",
]
