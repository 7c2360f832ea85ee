"""Scoring disparity: the metric functions, scoring a model on a data set, pictures of disparity.

- :mod:`.metrics`   — EPE, D1-all, bad-N, RMS and their aggregation over images or pixels;
- :mod:`.scoring`   — :func:`evaluate`: a model over a data set, scored as its benchmark scores it;
- :mod:`.visualize` — turbo-coloured disparity PNGs;
- :mod:`.baseline`  — the best constant guess, the floor a model must beat to have learnt matching.
"""

from .baseline import ConstantDisparity, ConstantGuess, constant_guess
from .metrics import MetricAccumulator, StereoMetrics, bad, d1_all, epe, rms, stereo_metrics
from .scoring import EvaluationResult, evaluate, format_results, require_scored_pixels
from .visualize import colorize_disparity, write_png

__all__ = [
    "ConstantDisparity", "ConstantGuess", "EvaluationResult", "MetricAccumulator", "StereoMetrics", "bad",
    "colorize_disparity", "constant_guess", "d1_all", "epe", "evaluate", "format_results", "require_scored_pixels", "rms",
    "stereo_metrics", "write_png",
]
