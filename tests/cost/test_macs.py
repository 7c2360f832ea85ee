"""MAC counting: fvcore with the correlation handle, FlopCounterMode agreement, fallback."""

from __future__ import annotations

import pytest

import fadnet_nas
from fadnet_nas.cost.macs import count_macs, flop_counter_macs, fvcore_macs
from fadnet_nas.model.correlation import correlation_macs

VARIANTS = ["fadnet-t", "fadnet-s", "fadnet-m", "fadnet++"]


@pytest.mark.parametrize("name", VARIANTS)
def test_fvcore_agrees_with_flop_counter_mode(name):
    model = fadnet_nas.build_model(fadnet_nas.variant(name))
    fv = fvcore_macs(model, 128, 256)
    fc = flop_counter_macs(model, 128, 256)
    # like with like: both count convolutions and our correlation identically ...
    assert fv.by_operator["conv"] == fc.by_operator["convolution"]
    assert fv.by_operator["correlation"] == fc.by_operator["correlation"]
    # ... and fvcore's extra batch-norm / grid-sample terms stay under 2 % of the total
    assert abs(fv.macs - fc.macs) / fc.macs < 0.02


def test_correlation_is_counted_with_its_formula():
    spec = fadnet_nas.variant("fadnet-s")
    report = fvcore_macs(fadnet_nas.build_model(spec), 128, 256)
    channels = spec.encoder_width(3)
    assert report.by_operator["correlation"] == correlation_macs((1, channels, 16, 32), 40)
    assert correlation_macs((1, 2, 1, 4), 6) == 2 * (4 + 3 + 2 + 1)


@pytest.mark.parametrize("name,released_gmacs", [("fadnet-t", 1.60), ("fadnet-s", 7.49), ("fadnet-m", 26.88), ("fadnet++", 101.34)])
def test_full_resolution_counts_match_the_released_models(name, released_gmacs):
    report = fvcore_macs(fadnet_nas.build_model(fadnet_nas.variant(name)), 576, 960)
    # the released figures have no correlation term (fvcore skipped it): compare without it
    without_correlation = (report.macs - report.by_operator["correlation"]) / 1e9
    assert abs(without_correlation - released_gmacs) < 0.006 * released_gmacs + 0.005


def test_fvcore_failure_falls_back_with_a_warning(monkeypatch):
    import fvcore.nn

    def broken(*args, **kwargs):
        raise RuntimeError("tracer exploded")

    monkeypatch.setattr(fvcore.nn, "FlopCountAnalysis", broken)
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    with pytest.warns(RuntimeWarning, match="fvcore could not count this model .*tracer exploded"):
        report = count_macs(model, 128, 256)
    assert report.counter == "FlopCounterMode" and report.macs == flop_counter_macs(model, 128, 256).macs
