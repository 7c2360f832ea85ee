"""The ``calib.txt`` of Middlebury (MiddEval3 and 2014) and ETH3D two-view scenes.

::

    cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
    cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
    doffs=131.111
    baseline=193.001
    width=2964
    height=1988
    ndisp=280
    isint=0
    vmin=31
    vmax=257
    dyavg=0.918
    dymax=1.516

``doffs`` is the x-difference of the principal points (``cam1 cx - cam0 cx``), so depth is
``baseline * f / (d + doffs)``. Keys not listed in :class:`StereoCalibration` are kept in
``extra``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

_REQUIRED = ("cam0", "cam1", "baseline", "width", "height")


@dataclass(frozen=True)
class StereoCalibration:
    """A parsed ``calib.txt``; ``baseline_mm`` is in the data set's unit (millimetres)."""

    cam0: Matrix3
    cam1: Matrix3
    baseline_mm: float
    width: int
    height: int
    doffs: float = 0.0
    ndisp: int | None = None
    isint: bool = False
    vmin: float | None = None
    vmax: float | None = None
    dyavg: float | None = None
    dymax: float | None = None
    extra: dict[str, str] = field(default_factory=dict)

    @property
    def focal_px(self) -> float:
        """Focal length of the left camera in pixels (``cam0[0][0]``)."""
        return self.cam0[0][0]

    def depth_mm(self, disparity: np.ndarray) -> np.ndarray:
        """Depth in millimetres for a left-view disparity map (inf where ``d + doffs <= 0``)."""
        d = np.asarray(disparity, dtype=np.float64) + self.doffs
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(d > 0, self.baseline_mm * self.focal_px / d, np.inf)


def _matrix(text: str, key: str, path: Path) -> Matrix3:
    rows = [row.split() for row in text.strip().lstrip("[").rstrip("]").split(";")]
    try:
        values = tuple(tuple(float(v) for v in row) for row in rows)
    except ValueError:
        values = ()
    if len(values) != 3 or any(len(row) != 3 for row in values):
        raise DataError(f"{path}: {key} must be a 3x3 matrix like [f 0 cx; 0 f cy; 0 0 1], got {text.strip()!r}")
    return values  # type: ignore[return-value]


def _number(raw: dict[str, str], key: str, path: Path, kind: type) -> float | int | None:
    if key not in raw:
        return None
    try:
        value = float(raw[key])
    except ValueError:
        raise DataError(f"{path}: {key} must be a number, got {raw[key]!r}") from None
    if kind is int:
        if value != int(value):
            raise DataError(f"{path}: {key} must be an integer, got {raw[key]!r}")
        return int(value)
    return value


def read_calibration(path: str | os.PathLike[str]) -> StereoCalibration:
    """Parse a Middlebury/ETH3D ``calib.txt``; a missing file or key is a :class:`DataError`.

    >>> calib = read_calibration("MiddEval3/trainingH/Adirondack/calib.txt")  # doctest: +SKIP
    >>> calib.ndisp, calib.baseline_mm  # doctest: +SKIP
    (145, 176.252)
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read calibration file ({exc})") from None
    raw: dict[str, str] = {}
    for number, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        key, sep, value = line.partition("=")
        if not sep:
            raise DataError(f"{path}: line {number} is not key=value: {line.strip()!r}")
        raw[key.strip()] = value.strip()
    for key in _REQUIRED:
        if key not in raw:
            raise DataError(f"{path}: missing key {key!r} (calib.txt needs {', '.join(_REQUIRED)})")
    known = {"cam0", "cam1", "baseline", "width", "height", "doffs", "ndisp", "isint", "vmin", "vmax", "dyavg", "dymax"}
    isint = _number(raw, "isint", path, int)
    doffs = _number(raw, "doffs", path, float)
    return StereoCalibration(
        cam0=_matrix(raw["cam0"], "cam0", path),
        cam1=_matrix(raw["cam1"], "cam1", path),
        baseline_mm=float(_number(raw, "baseline", path, float)),  # type: ignore[arg-type]
        width=int(_number(raw, "width", path, int)),  # type: ignore[arg-type]
        height=int(_number(raw, "height", path, int)),  # type: ignore[arg-type]
        doffs=0.0 if doffs is None else float(doffs),
        ndisp=_number(raw, "ndisp", path, int),  # type: ignore[arg-type]
        isint=bool(isint),
        vmin=_number(raw, "vmin", path, float),
        vmax=_number(raw, "vmax", path, float),
        dyavg=_number(raw, "dyavg", path, float),
        dymax=_number(raw, "dymax", path, float),
        extra={k: v for k, v in raw.items() if k not in known},
    )
