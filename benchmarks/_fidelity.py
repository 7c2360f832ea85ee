"""What the fidelity benchmarks share: Kendall's tau between two EPE lists, and the noise model of the references.

The search only needs an accuracy estimate to *order* specs the way a longer training would, so the
figure of merit is a rank correlation, not an error: ``bench_proxy_fidelity.py`` and
``bench_supernet_fidelity.py`` train the same specs with the estimate and with a run several times longer
and report :func:`kendall_tau` between the two EPE lists. Research code, kept out of the package (which
never imports it); ``tests/test_benchmark_fidelity.py`` checks it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def kendall_tau(a: Sequence[float], b: Sequence[float]) -> float:
    """Kendall's tau-b of two equally long sequences (ties in either count as neither order).

    >>> kendall_tau([1, 2, 3, 4], [10, 20, 30, 40])
    1.0
    >>> kendall_tau([1, 2, 3], [3, 2, 1])
    -1.0
    """
    if len(a) != len(b):
        raise ValueError(f"kendall_tau: sequences differ in length ({len(a)} vs {len(b)})")
    concordant = discordant = ties_a = ties_b = 0
    for i in range(len(a)):
        for j in range(i + 1, len(a)):
            da, db = a[i] - a[j], b[i] - b[j]
            if da == 0 and db == 0:
                continue
            if da == 0:
                ties_a += 1
            elif db == 0:
                ties_b += 1
            elif (da > 0) == (db > 0):
                concordant += 1
            else:
                discordant += 1
    denominator = math.sqrt((concordant + discordant + ties_a) * (concordant + discordant + ties_b))
    if denominator == 0:
        raise ValueError("kendall_tau: needs at least two distinct values in each sequence")
    return (concordant - discordant) / denominator


@dataclass(frozen=True)
class ReferenceNoise:
    """How far standalone references can be trusted to rank specs: a random-effects model of their log EPE.

    ``log EPE(spec, seed) = truth(spec) + noise``, the noise of one training seed independent, normal and of
    one size for every spec. :func:`reference_noise` estimates it from several seeds' runs of the same specs
    (one-way analysis of variance); :meth:`simulate` then draws seeds from the fitted model to tell what Kendall's
    tau against a mean of seeds can be at best, and what two runs of the same specs give each other, which the
    measured agreement between seeds checks. Logs, so that the noise is relative: rankings do not change.
    """

    #: shrunk spec means of log EPE (each spec's mean pulled towards the grand mean by its reliability)
    truth: tuple[float, ...]
    seeds: int
    #: standard deviation of the true log EPE over the specs
    spread: float
    #: standard deviation of one run's log EPE around its spec's truth
    noise: float

    def reliability(self, seeds: int) -> float:
        """Share of the variance of a ``seeds``-run mean that is spec-to-spec (1: noiseless)."""
        true, noise = self.spread ** 2, self.noise ** 2 / seeds
        return true / (true + noise) if true + noise > 0 else 0.0

    def simulate(self, draws: int = 2000, seed: int = 0) -> dict[str, tuple[float, float, float]]:
        """Kendall's tau, mean and 10th-90th percentiles over ``draws`` simulated sets of :attr:`seeds` runs:

        - ``truth vs mean``: a noiseless estimate against the mean of the seeds (the ceiling of any estimate);
        - ``run vs run``: one seed's references against another's;
        - ``run vs others' mean``: one seed against the mean of the other seeds.

        With no spread over the specs (the runs differ by noise alone) no ranking is true: every tau is NaN.
        """
        if self.spread == 0.0:
            nan = float("nan")
            return {k: (nan, nan, nan) for k in ("truth vs mean", "run vs run", "run vs others' mean")}
        rng = np.random.default_rng(seed)
        truth = np.asarray(self.truth)
        taus: dict[str, list[float]] = {"truth vs mean": [], "run vs run": [], "run vs others' mean": []}
        for _ in range(draws):
            runs = truth[:, None] + rng.normal(0.0, self.noise, (len(truth), max(self.seeds, 2)))
            taus["truth vs mean"].append(kendall_tau(truth, runs[:, : self.seeds].mean(1)))
            taus["run vs run"].append(kendall_tau(runs[:, 0], runs[:, 1]))
            taus["run vs others' mean"].append(kendall_tau(runs[:, 0], runs[:, 1: max(self.seeds, 2)].mean(1)))
        return {k: (float(np.mean(v)), float(np.percentile(v, 10)), float(np.percentile(v, 90))) for k, v in taus.items()}


def reference_noise(epes: Sequence[Sequence[float]]) -> ReferenceNoise:
    """Fit :class:`ReferenceNoise` to ``epes[spec][seed]`` (positive EPEs, every spec with the same two or more seeds).

    >>> model = reference_noise([[1.0, 1.1], [2.0, 2.2], [4.0, 3.6]])
    >>> round(model.noise, 3), model.reliability(2) > 0.9
    (0.07, True)
    """
    logs = np.log(np.asarray(epes, dtype=float))
    if logs.ndim != 2 or logs.shape[0] < 3 or logs.shape[1] < 2:
        raise ValueError(f"reference_noise: needs >= 3 specs of >= 2 seeds each, not shape {logs.shape}")
    specs, seeds = logs.shape
    means = logs.mean(1)
    within = float(((logs - means[:, None]) ** 2).sum() / (specs * (seeds - 1)))
    between = float(means.var(ddof=1))
    true = max(between - within / seeds, 0.0)
    shrink = math.sqrt(true / between) if between > 0 else 0.0
    truth = means.mean() + (means - means.mean()) * shrink
    return ReferenceNoise(tuple(float(t) for t in truth), seeds, math.sqrt(true), math.sqrt(within))


def disattenuated_correlation(estimate: Sequence[float], mean_of_runs: Sequence[float], noise: ReferenceNoise) -> tuple[float, float]:
    """(Pearson r of log ``estimate`` with log ``mean_of_runs`` (of ``noise.seeds`` runs), that r over the square root of
    their mean's reliability): the estimate's correlation with the noiseless truth, had the references none (Spearman's
    correction for attenuation; above 1 when the sample is too small to tell)."""
    a, b = np.log(np.asarray(estimate, dtype=float)), np.log(np.asarray(mean_of_runs, dtype=float))
    r = float(np.corrcoef(a, b)[0, 1])
    reliability = noise.reliability(noise.seeds)
    return r, r / math.sqrt(reliability) if reliability > 0 else float("nan")
