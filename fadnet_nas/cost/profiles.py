"""Device profiles: a latency model calibrated on measured points, for a device that isn't here.

A profile is a YAML file (``format: fadnet_nas.device_profile/1``) holding the fitted
parameters of a per-layer latency model, the points it was calibrated on (each with its
provenance: source, date, device, resolution, measured value), its leave-one-out errors on
those points and, for profiles measured with ``python -m fadnet_nas.profile``, its error on
held-out specs. Built-in profiles (``fadnet_nas/cost/device_profiles/*.yaml``) are the six
devices of the FADNet++ paper.

The latency model itself, its points and its fit are :mod:`fadnet_nas.cost.roofline`'s (re-exported here);
a profile may also hold the kernel-level model (:mod:`fadnet_nas.cost.kernel_model`).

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
from typing import Any

import yaml

from ..errors import ProfileError, SpecError
from ..files import Fields, atomic_write_text, read_yaml
from ..files.resources import BundledFiles
from ..spec import Spec, spec_from_dict
from ..spec.spec import MAX_INPUT_SIZE
from .kernel_model import KernelLatencyModel
from .layers import SpecCosts
from .roofline import (
    MODEL_KIND,
    RESIDUAL_SIGMA,
    LatencyModel,
    LatencyPoint,
    RooflineModel,
    fit,
    leave_one_out,
    mape,
    relative_errors,
)

__all__ = [
    "FORMAT", "MODEL_KIND", "PREDICTORS", "PROFILES", "RESIDUAL_SIGMA", "DeviceProfile", "LatencyModel", "LatencyPoint",
    "RooflineModel", "calibrate", "device_profile", "fit", "leave_one_out", "list_profiles", "load_profile", "mape",
    "profile_from_dict", "relative_errors",
]

FORMAT = "fadnet_nas.device_profile/1"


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
