"""Kendall's tau, the figure the proxy-fidelity benchmark reports."""

from __future__ import annotations

import math

import pytest

from fadnet_nas.search.fidelity import kendall_tau


def test_kendall_tau_counts_swapped_pairs_and_ties():
    assert kendall_tau([1, 2, 3, 4, 5], [1, 3, 2, 5, 4]) == pytest.approx(0.6)  # 2 of 10 pairs swapped
    assert kendall_tau([1, 1, 2], [1, 2, 3]) == pytest.approx(2 / math.sqrt(6))  # tau-b with a tie in a
    assert kendall_tau([3.0, 1.0, 2.0], [30.0, 10.0, 20.0]) == 1.0


def test_kendall_tau_rejects_what_it_cannot_rank():
    with pytest.raises(ValueError, match="length"):
        kendall_tau([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="distinct"):
        kendall_tau([1, 1], [2, 3])
