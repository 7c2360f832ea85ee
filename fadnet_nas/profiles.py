"""Device profiles: a latency model calibrated on measured points, for a device that isn't here.

A profile is a YAML file (``format: fadnet_nas.device_profile/1``) holding the fitted
parameters of a per-layer latency model, the points it was calibrated on (each with its
provenance: source, date, device, resolution, measured value), its leave-one-out errors on
those points and, for profiles measured with ``python -m fadnet_nas.profile``, its error on
held-out specs. Built-in profiles (``fadnet_nas/device_profiles/*.yaml``) are the six
devices of the FADNet++ paper.

**The model** is a per-layer roofline plus a per-layer overhead::

    latency_ms = sum_l max(macs_l / P, bytes_l / B) * 1e3  +  n_layers * c0

over every operator of the eval-mode forward (:mod:`fadnet_nas.costs`: fvcore MACs and
bytes read + written). ``P`` is the effective MAC rate, ``B`` the effective memory
bandwidth, ``c0`` the fixed cost of one operator (kernel launch, framework dispatch). Large
layers at low resolution (the 1/32, 1/64 encoder blocks, whose weights grow with E²) are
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
:mod:`fadnet_nas.published`), or fixed. numpy only, deterministic: refitting the same points
gives the same parameters. Leave-one-out refits the same way without the left-out point.

    >>> from fadnet_nas.profiles import builtin_profile
    >>> import fadnet_nas
    >>> profile = builtin_profile("agx")
    >>> round(profile.predict_ms(fadnet_nas.variant("fadnet-t"), 576, 960))  # doctest: +SKIP
    44
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from .atomic import atomic_write_text
from .costs import SpecCosts, spec_costs
from .errors import FadnetError, SpecError
from .spec import Spec, spec_from_dict
from .yamlio import read_yaml

FORMAT = "fadnet_nas.device_profile/1"
MODEL_KIND = "per-layer-roofline"
BUILTIN_DIR = Path(__file__).resolve().parent / "device_profiles"
_BALANCE_GRID = np.logspace(math.log10(0.5), math.log10(2000.0), 121)
#: Relative error a calibration point is expected to carry (scales the residuals against a prior).
RESIDUAL_SIGMA = 0.05


class ProfileError(FadnetError):
    """A device profile file is malformed; the message names the file and the key."""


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


@dataclass(frozen=True)
class LatencyModel:
    """``sum_l max(macs_l / P, bytes_l / B) + n_layers * c0``; see the module docstring."""

    macs_per_s: float  # P
    bytes_per_s: float  # B
    overhead_ms_per_layer: float  # c0
    bytes_per_element: float = 4.0  # fp32
    balance_source: str = "fitted"

    @property
    def balance_macs_per_byte(self) -> float:
        return self.macs_per_s / self.bytes_per_s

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
        balance_source: str | None = None, balance_prior: tuple[float, float] | None = None) -> LatencyModel:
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
    return LatencyModel(macs_per_s, macs_per_s / balance, overhead, bytes_per_element, source)


def relative_errors(model: LatencyModel, points: Sequence[LatencyPoint]) -> list[float]:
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
    """A named device's latency model, the points behind it and how well it predicts them."""

    name: str
    description: str
    model: LatencyModel
    points: tuple[LatencyPoint, ...]
    loo_errors: tuple[float, ...] = ()  # leave-one-out relative errors, one per point
    fit_errors: tuple[float, ...] = ()  # in-sample relative errors, one per point
    holdout: tuple[dict[str, Any], ...] = ()  # measured, not fitted: ratios, measured/predicted ms, error
    created_by: str = ""  # the command that wrote the file
    datasheet: dict[str, Any] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)  # where it was loaded from

    @property
    def loo_mape(self) -> float:
        return mape(self.loo_errors)

    @property
    def holdout_mape(self) -> float | None:
        return mape([h["error"] for h in self.holdout]) if self.holdout else None

    def predict_ms(self, spec: Spec, height: int, width: int) -> float:
        """Predicted eval-mode latency of ``spec`` at ``height x width`` (multiples of 64)."""
        return self.model.predict_costs_ms(spec_costs(spec, height, width))

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {"format": FORMAT, "name": self.name, "description": self.description}
        if self.created_by:
            data["created_by"] = self.created_by
        if self.datasheet:
            data["datasheet"] = dict(self.datasheet)
        data["model"] = self.model.to_dict()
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
        header = (f"# Device latency profile '{self.name}' (fadnet_nas.profiles): a per-layer roofline model\n"
                  f"# fitted on the points below. Written by: {self.created_by or 'fadnet_nas.profiles'}\n")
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

def _get(data: dict, key: str, kind: type | tuple, source: str, prefix: str = "", positive: bool = False) -> Any:
    where = f"{source}: {prefix}{key}"
    if key not in data:
        raise ProfileError(f"{where}: missing")
    value = data[key]
    if kind in (float, int) or kind == (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ProfileError(f"{where}: expected a number, got {value!r}")
        if positive and value <= 0:
            raise ProfileError(f"{where}: must be > 0, got {value!r}")
        return value
    if not isinstance(value, kind):
        raise ProfileError(f"{where}: expected {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def profile_from_dict(data: Any, source: str = "<profile>") -> DeviceProfile:
    """Validate a parsed profile file; errors name ``source`` and the key."""
    if not isinstance(data, dict):
        raise ProfileError(f"{source}: expected a mapping with a device profile, got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise ProfileError(f"{source}: format: expected {FORMAT!r}, got {data.get('format')!r}")
    name = _get(data, "name", str, source)
    model_data = _get(data, "model", dict, source)
    if model_data.get("kind") != MODEL_KIND:
        raise ProfileError(f"{source}: model.kind: expected {MODEL_KIND!r}, got {model_data.get('kind')!r}")
    model = LatencyModel(
        macs_per_s=float(_get(model_data, "macs_per_s", float, source, "model.", positive=True)),
        bytes_per_s=float(_get(model_data, "bytes_per_s", float, source, "model.", positive=True)),
        overhead_ms_per_layer=float(_get(model_data, "overhead_ms_per_layer", float, source, "model.")),
        bytes_per_element=float(_get(model_data, "bytes_per_element", float, source, "model.", positive=True)),
        balance_source=str(model_data.get("balance_source", "fitted")),
    )
    if model.overhead_ms_per_layer < 0:
        raise ProfileError(f"{source}: model.overhead_ms_per_layer: must be >= 0, got {model.overhead_ms_per_layer}")
    raw_points = _get(data, "points", list, source)
    points = []
    for i, raw in enumerate(raw_points):
        prefix = f"points[{i}]."
        if not isinstance(raw, dict):
            raise ProfileError(f"{source}: points[{i}]: expected a mapping, got {raw!r}")
        try:
            spec = spec_from_dict(_get(raw, "spec", dict, source, prefix), f"{source}: {prefix}spec")
        except SpecError as exc:
            raise ProfileError(str(exc)) from None
        points.append(LatencyPoint(
            spec, int(_get(raw, "height", int, source, prefix, positive=True)),
            int(_get(raw, "width", int, source, prefix, positive=True)),
            float(_get(raw, "latency_ms", float, source, prefix, positive=True)),
            str(_get(raw, "source", str, source, prefix)), str(raw.get("date", "")), str(raw.get("device", "")),
            dict(raw.get("details") or {}),
        ))
    accuracy = data.get("accuracy") or {}
    if not isinstance(accuracy, dict):
        raise ProfileError(f"{source}: accuracy: expected a mapping, got {accuracy!r}")
    loo = tuple(float(e) for e in accuracy.get("loo_errors") or ())
    if loo and len(loo) != len(points):
        raise ProfileError(f"{source}: accuracy.loo_errors: expected {len(points)} values (one per point), got {len(loo)}")
    fit_errors = tuple(float(e) for e in accuracy.get("fit_errors") or ())
    holdout = data.get("holdout") or []
    if not isinstance(holdout, list) or any(not isinstance(h, dict) or "error" not in h for h in holdout):
        raise ProfileError(f"{source}: holdout: expected a list of mappings with an 'error' key")
    return DeviceProfile(name, str(data.get("description", "")), model, tuple(points), loo, fit_errors,
                         tuple(holdout), str(data.get("created_by", "")), dict(data.get("datasheet") or {}))


def load_profile(path: str | Path) -> DeviceProfile:
    """Read and validate a profile file."""
    path = Path(path)
    try:
        data = read_yaml(path, "device profile")
    except SpecError as exc:
        raise ProfileError(str(exc)) from None
    return dataclasses.replace(profile_from_dict(data, str(path)), path=path)


def builtin_profile_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.yaml"))


def builtin_profile(name: str) -> DeviceProfile:
    path = BUILTIN_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ProfileError(f"unknown device profile {name!r}; built-in: {', '.join(builtin_profile_names())}")
    return load_profile(path)


def is_profile_reference(value: str) -> bool:
    """Whether ``--device VALUE`` names a profile (a file or a built-in) rather than a torch device."""
    return value.endswith((".yaml", ".yml")) or Path(value).is_file() or value in builtin_profile_names()


def resolve_profile(value: str) -> DeviceProfile:
    """A profile from a file path or a built-in name."""
    if value in builtin_profile_names() and not Path(value).is_file():
        return builtin_profile(value)
    return load_profile(value)
