"""Device profiles: a latency model calibrated on measured points, for a device that isn't here.

A profile is a YAML file (``format: fadnet_nas.device_profile/1``) holding the fitted
parameters of a per-layer latency model, the points it was calibrated on (each with its
provenance: source, date, device, resolution, measured value), its leave-one-out errors on
those points and, for profiles measured with ``python -m fadnet_nas.profile``, its error on
held-out specs. Built-in profiles (``fadnet_nas/cost/device_profiles/*.yaml``) are the six
devices of the FADNet++ paper.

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

    >>> from fadnet_nas.cost.profiles import device_profile
    >>> import fadnet_nas
    >>> profile = device_profile("agx")
    >>> round(profile.predict_ms(fadnet_nas.variant("fadnet-t"), 576, 960))  # doctest: +SKIP
    44
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np
import yaml

from ..errors import FadnetError, ProfileError, SpecError
from ..files import Fields, atomic_write_text, read_yaml
from ..files.resources import BundledFiles
from ..spec import Spec, spec_from_dict
from ..spec.spec import MAX_INPUT_SIZE
from .kernel_model import KernelLatencyModel
from .layers import SpecCosts, spec_costs

FORMAT = "fadnet_nas.device_profile/1"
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


# ----------------------------------------------------------------------------------------- fit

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


# ------------------------------------------------------------------------------------ profile

@dataclass(frozen=True)
class DeviceProfile:
    """A named device's latency model, the points behind it and how well it predicts them.

    ``roofline`` is always fitted on the points; ``model`` is what predicts: the roofline itself, or a
    kernel-level model where the profile was built with one (``python -m fadnet_nas.profile`` on an eager backend).
    """

    name: str
    description: str
    roofline: RooflineModel
    points: tuple[LatencyPoint, ...]
    loo_errors: tuple[float, ...] = ()  # leave-one-out relative errors, one per point
    fit_errors: tuple[float, ...] = ()  # in-sample relative errors, one per point
    holdout: tuple[dict[str, Any], ...] = ()  # measured, not fitted: ratios, measured/predicted ms, error
    created_by: str = ""  # the command that wrote the file
    datasheet: dict[str, Any] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)  # where it was loaded from
    backend: str = "eager"  # what the points were measured with (fadnet_nas.deploy.runtime)
    precision: str = "fp32"
    #: the model that predicts (None: the roofline)
    model: LatencyModel = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.model is None:
            object.__setattr__(self, "model", self.roofline)

    def predict_spec_ms(self, spec: Spec, height: int, width: int, costs: SpecCosts | None = None) -> float:
        """Predicted latency of ``spec`` by the profile's :attr:`model`."""
        value = self.model.predict_spec_ms(spec, height, width, self.precision, costs)
        if not (math.isfinite(value) and value > 0):  # the fields are checked when loaded; their sum must be a time too
            raise ProfileError(f"{self.path or f'built-in profile {self.name!r}'}: {self.model.file_key}: predicts {value} "
                               f"ms for {spec.name} (E={spec.encoder_ratio} D={spec.decoder_ratio}) at {height}x{width}, "
                               "not a latency; measure the device again with python -m fadnet_nas.profile")
        return value

    def require_runtime(self, runtime: Any) -> None:
        """Refuse to predict for another backend or precision than the points were measured with."""
        if (runtime.backend, runtime.precision) != (self.backend, self.precision):
            where = self.path or f"built-in profile {self.name!r}"
            raise ProfileError(f"{where}: measured with backend {self.backend}, precision {self.precision}, not "
                               f"{runtime.backend}/{runtime.precision}; build a profile measured with backend "
                               f"{runtime.backend} and precision {runtime.precision} (python -m fadnet_nas.profile), "
                               "or measure on a local device")

    @property
    def loo_mape(self) -> float:
        return mape(self.loo_errors)

    @property
    def holdout_mape(self) -> float | None:
        return mape([h["error"] for h in self.holdout]) if self.holdout else None

    def predict_ms(self, spec: Spec, height: int, width: int) -> float:
        """Predicted eval-mode latency of ``spec`` at ``height x width`` (multiples of 64)."""
        return self.predict_spec_ms(spec, height, width)

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {"format": FORMAT, "name": self.name, "description": self.description}
        if self.created_by:
            data["created_by"] = self.created_by
        if self.datasheet:
            data["datasheet"] = dict(self.datasheet)
        data["runtime"] = {"backend": self.backend, "precision": self.precision}
        data[RooflineModel.file_key] = self.roofline.to_dict()
        if self.model is not self.roofline:
            data[self.model.file_key] = self.model.to_dict()
        data["accuracy"] = {
            "loo_errors": [round(e, 6) for e in self.loo_errors],
            "loo_mape_percent": round(self.loo_mape, 3) if self.loo_errors else None,
            "loo_max_abs_percent": round(100 * max(map(abs, self.loo_errors)), 3) if self.loo_errors else None,
            "fit_errors": [round(e, 6) for e in self.fit_errors],
        }
        if self.holdout:
            data["accuracy"]["holdout_mape_percent"] = round(self.holdout_mape or 0.0, 3)
            data["holdout"] = [dict(h) for h in self.holdout]
        data["points"] = [p.to_dict() for p in self.points]
        return data

    def dumps(self) -> str:
        header = (f"# Device latency profile '{self.name}' (fadnet_nas.cost.profiles): a per-layer roofline model\n"
                  f"# fitted on the points below. Written by: {self.created_by or 'fadnet_nas.cost.profiles'}\n")
        return header + yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=110)

    def dump(self, path: str | Path) -> None:
        atomic_write_text(path, self.dumps())


def calibrate(name: str, description: str, points: Sequence[LatencyPoint], balance: float | None = None,
              balance_source: str | None = None, bytes_per_element: float = 4.0,
              balance_prior: tuple[float, float] | None = None, **extra: Any) -> DeviceProfile:
    """Fit ``points`` and compute the leave-one-out and in-sample errors: a complete profile."""
    model = fit(points, balance, bytes_per_element, balance_source, balance_prior)
    needed = 3 if balance is not None or balance_prior is not None else 4
    loo = leave_one_out(points, balance, bytes_per_element, balance_prior) if len(points) >= needed else []
    return DeviceProfile(name, description, model, tuple(points), tuple(loo), tuple(relative_errors(model, points)), **extra)


# ------------------------------------------------------------------------------------ loading

#: the models a profile file may hold besides its roofline, each under its :attr:`LatencyModel.file_key`
PREDICTORS: tuple[type, ...] = (KernelLatencyModel,)


def profile_from_dict(data: Any, source: str = "<profile>") -> DeviceProfile:
    """Validate a parsed profile file; errors name ``source`` and the key."""
    fields = Fields(source, error=ProfileError)
    if not isinstance(data, dict):
        raise ProfileError(f"{source}: expected a mapping with a device profile, got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise fields.fail("format", f"expected {FORMAT!r}, got {data.get('format')!r}")
    name = fields.string("name", fields.present(data, "name"))
    description = fields.string("description", data.get("description", ""), non_empty=False)
    created_by = fields.string("created_by", data.get("created_by", ""), non_empty=False)
    model_data = fields.present(data, "model")
    model_fields = fields.at("model")
    model_fields.mapping(model_data, ("kind", "macs_per_s", "bytes_per_s", "overhead_ms_per_layer", "bytes_per_element",
                                      "balance_macs_per_byte", "balance_source"))
    if model_data.get("kind") != MODEL_KIND:
        raise model_fields.fail("kind", f"expected {MODEL_KIND!r}, got {model_data.get('kind')!r}")

    def model_number(key: str, **bounds: Any) -> float:
        return model_fields.number(key, model_fields.present(model_data, key), **bounds)

    roofline = RooflineModel(
        macs_per_s=model_number("macs_per_s", positive=True),
        bytes_per_s=model_number("bytes_per_s", positive=True),
        overhead_ms_per_layer=model_number("overhead_ms_per_layer", minimum=0.0),
        bytes_per_element=model_number("bytes_per_element", positive=True),
        balance_source=model_fields.string("balance_source", model_data.get("balance_source", "fitted")),
    )
    raw_points = fields.sequence("points", fields.present(data, "points"))
    points = []
    for i, raw in enumerate(raw_points):
        point = fields.at(f"points[{i}]")
        if not isinstance(raw, dict):
            raise fields.fail(f"points[{i}]", f"expected a mapping, got {raw!r}")
        try:
            spec = spec_from_dict(point.present(raw, "spec"), f"{source}: points[{i}].spec")
        except SpecError as exc:
            raise ProfileError(str(exc)) from None
        details = raw.get("details") or {}
        if not isinstance(details, dict):
            raise point.fail("details", f"expected a mapping, got {details!r}")
        points.append(LatencyPoint(
            spec, point.integer("height", point.present(raw, "height"), maximum=MAX_INPUT_SIZE),
            point.integer("width", point.present(raw, "width"), maximum=MAX_INPUT_SIZE),
            point.number("latency_ms", point.present(raw, "latency_ms"), positive=True),
            point.string("source", point.present(raw, "source"), non_empty=False),
            str(raw.get("date", "")), str(raw.get("device", "")), dict(details),
        ))
    accuracy = data.get("accuracy") or {}
    if not isinstance(accuracy, dict):
        raise fields.fail("accuracy", f"expected a mapping, got {accuracy!r}")
    acc = fields.at("accuracy")

    def errors(key: str) -> tuple[float, ...]:
        values = acc.sequence(key, accuracy.get(key) or [], what="a list of numbers")
        return tuple(acc.number(f"{key}[{i}]", v) for i, v in enumerate(values))

    loo, fit_errors = errors("loo_errors"), errors("fit_errors")
    if loo and len(loo) != len(points):
        raise acc.fail("loo_errors", f"expected {len(points)} values (one per point), got {len(loo)}")
    holdout = data.get("holdout") or []
    if not isinstance(holdout, list) or any(not isinstance(h, dict) or "error" not in h for h in holdout):
        raise fields.fail("holdout", "expected a list of mappings with an 'error' key")
    for i, row in enumerate(holdout):
        fields.at(f"holdout[{i}]").number("error", row["error"])
    datasheet = data.get("datasheet") or {}
    if not isinstance(datasheet, dict):
        raise fields.fail("datasheet", f"expected a mapping, got {datasheet!r}")
    runtime = data.get("runtime") or {}  # profiles written before backends existed are eager fp32
    if not isinstance(runtime, dict):
        raise fields.fail("runtime", f"expected a mapping with backend and precision, got {runtime!r}")
    from ..deploy.runtime import BACKENDS, PRECISIONS

    backend, precision = runtime.get("backend", "eager"), runtime.get("precision", "fp32")
    if backend not in BACKENDS:
        raise fields.fail("runtime.backend", f"expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if precision not in PRECISIONS:
        raise fields.fail("runtime.precision", f"expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    model = None  # the roofline, unless the file holds a model that predicts instead
    for kind in PREDICTORS:
        if data.get(kind.file_key) is not None:
            model = kind.from_dict(data[kind.file_key], fields.at(kind.file_key))
    return DeviceProfile(name, description, roofline, tuple(points), loo, fit_errors, tuple(holdout), created_by,
                         dict(datasheet), backend=backend, precision=precision, model=model)


def load_profile(path: str | Path) -> DeviceProfile:
    """Read and validate a profile file."""
    path = Path(path)
    data = read_yaml(path, "device profile", ProfileError)
    return dataclasses.replace(profile_from_dict(data, str(path)), path=path)


#: The built-in profiles: the six devices of the FADNet++ paper.
PROFILES = BundledFiles("fadnet_nas.cost.device_profiles", "device profile", ProfileError)


def list_profiles() -> list[str]:
    """Names of the built-in device profiles."""
    return PROFILES.names()


def device_profile(name: str) -> DeviceProfile:
    """The built-in profile called ``name`` (e.g. ``agx``)."""
    return load_profile(PROFILES.path(name))
