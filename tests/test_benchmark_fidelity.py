"""Kendall's tau and the references' noise model, the figures the fidelity benchmarks report (benchmarks/_fidelity.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .helpers import benchmark_module

_fidelity = benchmark_module("_fidelity")
disattenuated_correlation, kendall_tau, reference_noise = (
    _fidelity.disattenuated_correlation, _fidelity.kendall_tau, _fidelity.reference_noise)


def test_kendall_tau_counts_swapped_pairs_and_ties():
    assert kendall_tau([1, 2, 3, 4, 5], [1, 3, 2, 5, 4]) == pytest.approx(0.6)  # 2 of 10 pairs swapped
    assert kendall_tau([1, 1, 2], [1, 2, 3]) == pytest.approx(2 / math.sqrt(6))  # tau-b with a tie in a
    assert kendall_tau([3.0, 1.0, 2.0], [30.0, 10.0, 20.0]) == 1.0


def test_kendall_tau_rejects_what_it_cannot_rank():
    with pytest.raises(ValueError, match="length"):
        kendall_tau([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="distinct"):
        kendall_tau([1, 1], [2, 3])


def test_reference_noise_recovers_a_known_spread_and_noise():
    rng = np.random.default_rng(1)
    truth = rng.normal(1.0, 0.3, 400)  # log EPE of 400 specs, 4 seeds each with noise 0.2
    runs = np.exp(truth[:, None] + rng.normal(0.0, 0.2, (400, 4)))
    model = reference_noise(runs.tolist())
    assert model.spread == pytest.approx(0.3, rel=0.1)
    assert model.noise == pytest.approx(0.2, rel=0.1)
    assert model.reliability(4) == pytest.approx(0.09 / (0.09 + 0.04 / 4), rel=0.05)
    assert model.reliability(4) > model.reliability(1)


def test_reference_noise_simulation_bounds_what_an_estimate_can_reach():
    noiseless = reference_noise([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])
    assert noiseless.noise == 0.0 and noiseless.reliability(2) == 1.0
    assert noiseless.simulate(draws=10)["truth vs mean"] == (1.0, 1.0, 1.0)
    rng = np.random.default_rng(2)
    truth = np.linspace(0.0, 1.0, 12)
    noisy = reference_noise(np.exp(truth[:, None] + rng.normal(0.0, 0.3, (12, 3))).tolist())
    sim = noisy.simulate(draws=300)
    # a noiseless estimate agrees with the mean of three seeds better than one run with another
    assert 0.0 < sim["run vs run"][0] < sim["run vs others' mean"][0] < sim["truth vs mean"][0] < 1.0
    for mean, low, high in sim.values():
        assert low <= mean <= high
    r, corrected = disattenuated_correlation(np.exp(noisy.truth), np.exp(truth), noisy)
    assert corrected >= r > 0.5


def test_reference_noise_needs_several_seeds_of_several_specs():
    with pytest.raises(ValueError, match="seeds"):
        reference_noise([[1.0], [2.0], [3.0]])
    with pytest.raises(ValueError, match="specs"):
        reference_noise([[1.0, 1.1], [2.0, 2.1]])


def test_reference_noise_without_spread_over_specs_ranks_nothing():
    # every spec's seeds scatter alike around one value: the fit finds no spec-to-spec variance
    pure_noise = reference_noise([[1.0, 2.0], [2.0, 1.0], [1.5, 1.4]])
    assert pure_noise.spread == 0.0 and pure_noise.reliability(2) == 0.0
    assert all(math.isnan(v) for stats in pure_noise.simulate(draws=5).values() for v in stats)
