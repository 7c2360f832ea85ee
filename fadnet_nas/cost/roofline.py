"""The per-layer roofline latency model, the measured points it is fitted on, and the fit.

**The model** is a per-layer roofline plus a per-layer overhead::

    latency_ms = sum_l max(macs_l / P, bytes_l / B) * 1e3  +  n_layers * c0

over every operator of the eval-mode forward (:mod:`fadnet_nas.cost.layers`: fvcore MACs and
bytes read + written). ``P`` is the effective MAC rate, ``B`` the effective memory bandwidth,
``c0`` the fixed cost of one operator (kernel launch, framework dispatch). Large layers at low
resolution (the 1/32, 1/64 encoder blocks, whose weights grow with E²) are
compute-bound, while the full- and half-resolution decoder layers (activations that grow
with D) are memory-bound, so raising E and raising D move the prediction differently.

**Fitting.** Write ``k = P / B`` (the device's balance, MACs per byte). For a fixed ``k``
the model is linear in ``1/P`` and ``c0``: ``y = (1/P) * sum_l max(macs_l, k * bytes_l) +
c0 * n_layers``, fitted by non-negative least squares on *relative* errors (every point
counts by its percentage error, whatever its size). ``k`` itself is chosen on a log grid
(0.5 … 2000 MAC/byte, refined once) by the same criterion: free when there are enough
points (measured profiles, 5+ specs), or with a log-normal prior around a known value
(the built-in profiles: four published points are too few for three free parameters, so
``k`` is pulled towards the datasheet ratio of peak fp32 rate to bandwidth; see
:mod:`fadnet_nas.cost.paper_profiles`), or fixed. numpy only, deterministic: refitting the same points
gives the same parameters. Leave-one-out refits the same way without the left-out point.

    >>> from fadnet_nas.cost.roofline import RooflineModel
    >>> model = RooflineModel(macs_per_s=1e12, bytes_per_s=1e11, overhead_ms_per_layer=0.01)
    >>> model.balance_macs_per_byte
    10.0

Device profiles (:mod:`fadnet_nas.cost.profiles`) hold a fitted model with its points and errors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from ..errors import FadnetError
from ..spec import Spec
from .layers import SpecCosts, spec_costs

MODEL_KIND = "per-layer-roofline"
_BALANCE_GRID = np.logspace(math.log10(0.5), math.log10(2000.0), 121)
#: Relative error a calibration point is expected to carry (scales the residuals against a prior).
RESIDUAL_SIGMA = 0.05


@dataclass(frozen=True)
class LatencyPoint:
    """One measured latency, with where it came from."""

    spec: Spec
    height: int
    width: int
    latency_ms: float
    source: str  # who measured it and how ("FADNet++ paper, Tables 9-10", "python -m …")
    date: str = ""
    device: str = ""  # a description of the hardware and software it ran on
    details: dict[str, Any] = field(default_factory=dict)  # e.g. repeats, spread, torch version

    def costs(self) -> SpecCosts:
        return spec_costs(self.spec, self.height, self.width)

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "encoder_ratio": self.spec.encoder_ratio, "decoder_ratio": self.spec.decoder_ratio,
            "height": self.height, "width": self.width, "latency_ms": float(self.latency_ms),
            "source": self.source, "date": self.date, "device": self.device,
        }
        if self.details:
            data["details"] = dict(self.details)
        data["spec"] = self.spec.to_dict()
        return data


class LatencyModel(Protocol):
    """What a device profile predicts with: the per-layer roofline (:class:`RooflineModel`) or the kernel-level
    model (:class:`~fadnet_nas.cost.kernel_model.KernelLatencyModel`).

    The contract: :meth:`predict_spec_ms` returns the eval-mode latency in milliseconds of one forward of ``spec``
    at ``height x width`` (multiples of 64) run in ``precision``, computed from the spec alone (shapes, never a
    forward on a real device), the same value every call; ``costs``, when given, are that spec's
    :func:`~fadnet_nas.cost.layers.spec_costs` at that size, which a model may use instead of computing them. A
    model is immutable once calibrated. :meth:`to_dict` is what the profile file stores under :attr:`file_key`,
    and the model's ``from_dict`` reads it back, checked.
    """

    #: the key of a profile file the model is stored under (``model``, ``kernel_model``)
    file_key: ClassVar[str]

    def predict_spec_ms(self, spec: Spec, height: int, width: int, precision: str = "fp32",
                        costs: SpecCosts | None = None) -> float: ...

    def to_dict(self) -> dict[str, Any]: ...


@dataclass(frozen=True)
class RooflineModel:
    """``sum_l max(macs_l / P, bytes_l / B) + n_layers * c0``; see the module docstring. A :class:`LatencyModel`."""

    file_key: ClassVar[str] = "model"

    macs_per_s: float  # P
    bytes_per_s: float  # B
    overhead_ms_per_layer: float  # c0
    bytes_per_element: float = 4.0  # fp32
    balance_source: str = "fitted"

    @property
    def balance_macs_per_byte(self) -> float:
        return self.macs_per_s / self.bytes_per_s

    def predict_spec_ms(self, spec: Spec, height: int, width: int, precision: str = "fp32",
                        costs: SpecCosts | None = None) -> float:
        """Predicted latency from the per-layer costs (the precision is in ``bytes_per_element``, fixed when fitted)."""
        return self.predict_costs_ms(costs or spec_costs(spec, height, width))

    def predict_costs_ms(self, costs: SpecCosts) -> float:
        macs, elements = (np.asarray(a) for a in costs.arrays())
        seconds = np.maximum(macs / self.macs_per_s, elements * self.bytes_per_element / self.bytes_per_s).sum()
        return float(seconds * 1e3 + len(costs.layers) * self.overhead_ms_per_layer)

    def breakdown_ms(self, costs: SpecCosts) -> dict[str, float]:
        """Predicted milliseconds per half (encoder / decoder / other), overhead included."""
        totals: dict[str, float] = {}
        for layer in costs.layers:
            t = max(layer.macs / self.macs_per_s, layer.elements * self.bytes_per_element / self.bytes_per_s) * 1e3
            totals[layer.half] = totals.get(layer.half, 0.0) + t + self.overhead_ms_per_layer
        return totals

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": MODEL_KIND, "macs_per_s": float(self.macs_per_s), "bytes_per_s": float(self.bytes_per_s),
            "overhead_ms_per_layer": float(self.overhead_ms_per_layer),
            "bytes_per_element": float(self.bytes_per_element),
            "balance_macs_per_byte": float(self.balance_macs_per_byte), "balance_source": self.balance_source,
        }


def _features(points: Sequence[LatencyPoint], bytes_per_element: float) -> list[tuple[np.ndarray, np.ndarray, int, float]]:
    rows = []
    for point in points:
        macs, elements = (np.asarray(a) for a in point.costs().arrays())
        rows.append((macs, elements * bytes_per_element, len(macs), float(point.latency_ms)))
    return rows


def _nnls2(a: np.ndarray) -> tuple[np.ndarray, float]:
    """min ||a x - 1||² over x >= 0 for a two-column ``a`` (enumerates the active sets)."""
    target = np.ones(a.shape[0])
    candidates = []
    x, *_ = np.linalg.lstsq(a, target, rcond=None)
    if np.all(x >= 0):
        candidates.append(x)
    for j in range(2):
        col = a[:, j]
        xj = max(float(col @ target) / float(col @ col), 0.0) if col @ col > 0 else 0.0
        candidates.append(np.array([xj, 0.0]) if j == 0 else np.array([0.0, xj]))
    best = min(candidates, key=lambda v: float(np.sum((a @ v - target) ** 2)))
    return best, float(np.sum((a @ best - target) ** 2))


def _fit_at_balance(rows, balance: float) -> tuple[float, float, float]:  # noqa: ANN001
    """(seconds per MAC, overhead ms per layer, squared relative residual) at balance ``k``."""
    a = np.array([[np.maximum(m, balance * b).sum() * 1e3 / y, n / y] for m, b, n, y in rows])
    scale = a.max(axis=0)
    scale[scale == 0] = 1.0
    x, residual = _nnls2(a / scale)
    x = x / scale
    return float(x[0]), float(x[1]), residual


def _choose_balance(rows, prior: tuple[float, float] | None) -> float:  # noqa: ANN001
    """The balance minimising relative squared error (+ the log-normal prior, if any)."""
    def objective(k: float) -> float:
        value = _fit_at_balance(rows, k)[2] / RESIDUAL_SIGMA**2
        if prior is not None:
            value += (math.log(k / prior[0]) / prior[1]) ** 2
        return value

    scores = [objective(float(k)) for k in _BALANCE_GRID]
    best = int(np.argmin(scores))
    lo, hi = _BALANCE_GRID[max(best - 1, 0)], _BALANCE_GRID[min(best + 1, len(_BALANCE_GRID) - 1)]
    fine = np.logspace(math.log10(lo), math.log10(hi), 41)
    return float(fine[int(np.argmin([objective(float(k)) for k in fine]))])


def fit(points: Sequence[LatencyPoint], balance: float | None = None, bytes_per_element: float = 4.0,
        balance_source: str | None = None, balance_prior: tuple[float, float] | None = None) -> RooflineModel:
    """Fit the latency model to ``points``.

    ``balance`` (MACs per byte) fixes ``P / B`` (2 points suffice); otherwise it is searched on
    a log grid, free (3 points or more) or with ``balance_prior = (k0, sigma)``: a log-normal
    prior ``(ln(k / k0) / sigma)²`` added to the squared relative residuals scaled by
    :data:`RESIDUAL_SIGMA` (2 points or more).
    """
    needed = 2 if balance is not None or balance_prior is not None else 3
    if len(points) < needed:
        raise FadnetError(f"fitting this latency model needs at least {needed} points, got {len(points)}")
    rows = _features(points, bytes_per_element)
    if balance is None:
        balance = _choose_balance(rows, balance_prior)
        source = balance_source or "fitted"
    else:
        source = balance_source or "given"
    seconds_per_mac, overhead, _ = _fit_at_balance(rows, balance)
    if seconds_per_mac <= 0:
        # nothing scales with size in these points: keep a tiny rate so the model stays defined
        seconds_per_mac = 1e-18
    macs_per_s = 1.0 / seconds_per_mac
    return RooflineModel(macs_per_s, macs_per_s / balance, overhead, bytes_per_element, source)


def relative_errors(model: RooflineModel, points: Sequence[LatencyPoint]) -> list[float]:
    """(predicted - measured) / measured for every point."""
    return [model.predict_costs_ms(p.costs()) / p.latency_ms - 1.0 for p in points]


def leave_one_out(points: Sequence[LatencyPoint], balance: float | None = None, bytes_per_element: float = 4.0,
                  balance_prior: tuple[float, float] | None = None) -> list[float]:
    """Relative error on each point of the model fitted (the same way) on all the others."""
    errors = []
    for i, point in enumerate(points):
        rest = [p for j, p in enumerate(points) if j != i]
        model = fit(rest, balance, bytes_per_element, balance_prior=balance_prior)
        errors.append(model.predict_costs_ms(point.costs()) / point.latency_ms - 1.0)
    return errors


def mape(errors: Sequence[float]) -> float:
    """Mean absolute percentage error of relative errors, in percent."""
    return 100.0 * float(np.mean(np.abs(errors))) if len(errors) else float("nan")
