"""The embedded default data set: FlyingThings3D-like stereo pairs generated on the fly.

Each sample is a slanted, textured background plane and 3–8 textured foreground objects
(ellipses and star-shaped polygons), each a plane with constant or slanted disparity
``d(x, y) = d0 + bx (x - cx) + by (y - cy)`` in left-view coordinates. Nearer (larger
disparity) surfaces hide farther ones in each view independently, so occlusions are
physically consistent.

The right view is rendered by inverse mapping per layer: left pixel ``(x, y)`` of a plane
sits at right pixel ``(x - d, y)``, and a plane inverts in closed form,
``x = (xr + d0 - bx cx + by (y - cy)) / (1 - bx)``, so each right pixel samples the layer's
texture exactly where the surface lands (bilinear, sub-pixel correct); layers are then
composited by disparity. Warping the right view by the ground-truth left disparity therefore
reproduces the left view on non-occluded pixels (up to interpolation of the texture).

``nonocc`` marks left pixels visible in the right view: inside the right frame and not
hidden there by a nearer surface. Samples are deterministic per ``(seed, split, index)``; the
photometric changes (per-view gain, bias, gamma, noise) draw from their own stream, so
``photometric=False`` gives the same scene with clean views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from torch.utils.data import Dataset

from .base import Transform
from .sample import Split, StereoSample, check_split
from .textures import photometric_change, pixel_grid, random_texture

#: Sample counts when none is given: "train" (and "all") and "val".
DEFAULT_COUNTS = {"train": 1000, "all": 1000, "val": 100}
_STREAMS = {"train": 0, "all": 0, "val": 1}
_EPS_DISP = 1e-3


#: bytes per pixel a generated sample holds at least: two float32 RGB views, a float32 disparity, a validity mask
SAMPLE_BYTES_PER_PIXEL = 2 * 3 * 4 + 4 + 1


@dataclass(frozen=True)
class SyntheticConfig:
    """Size and content of generated samples.

    ``max_disp`` (pixels) defaults to ``min(width / 4, 64)``; background disparities stay in
    ``[0, 0.35 max_disp]`` and object disparities in ``[0.25 max_disp, max_disp]``.

    Difficulty, each 1.0 for the FlyingThings-like scenes (those values give the same samples
    as before the knobs existed): ``photometric`` scales the per-view camera differences (gain,
    bias, gamma, noise; 0 or False: identical cameras), ``weak_texture`` the chance of weakly
    textured surfaces and patches, ``repetitive`` that of stripes and checkers, ``slant`` the
    largest surface slopes. ``texture_cell`` (pixels, 2..48) is the finest feature of noise
    textures (2: every scale).
    """

    height: int = 256
    width: int = 512
    max_disp: float | None = None
    min_objects: int = 3
    max_objects: int = 8
    photometric: bool | float = True
    weak_texture: float = 1.0
    repetitive: float = 1.0
    slant: float = 1.0
    texture_cell: int = 2

    def __post_init__(self) -> None:
        for key in ("photometric", "weak_texture", "repetitive", "slant"):
            if not 0.0 <= float(getattr(self, key)) <= 2.0:
                raise ValueError(f"{key} must be in [0, 2], got {getattr(self, key)}")
        if not 2 <= self.texture_cell <= 48:
            raise ValueError(f"texture_cell must be in [2, 48] pixels, got {self.texture_cell}")
        if self.height < 16 or self.width < 16:
            raise ValueError(f"synthetic size must be at least 16x16, got {self.height}x{self.width}")
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(f"need 1 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}")
        if self.max_disp is not None and not 0 < self.max_disp < self.width:
            raise ValueError(f"max_disp must be in (0, width), got {self.max_disp}")

    @property
    def resolved_max_disp(self) -> float:
        """``max_disp``, or its default ``min(width / 4, 64)``."""
        return float(self.max_disp) if self.max_disp is not None else min(self.width / 4.0, 64.0)


@dataclass(frozen=True)
class _Layer:
    """A planar surface with a shape (``None`` = everywhere) and a texture in left coordinates."""

    d0: float
    bx: float
    by: float
    cx: float
    cy: float
    radius: float  # half-size of the square box around (cx, cy) that holds the shape
    slack: float  # |d - d0| <= slack inside the box
    texture: np.ndarray
    origin: tuple[int, int]  # (x, y) of texture pixel [0, 0] in left coordinates
    ellipse: tuple[float, float, float] | None = None  # (a, b, angle)
    polygon: np.ndarray | None = None  # (n, 2) vertices

    def disparity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.d0 + self.bx * (x - self.cx) + self.by * (y - self.cy)

    def left_x(self, xr: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Left-view x of the surface point seen at right-view ``xr`` (exact for a plane)."""
        return (xr + self.d0 - self.bx * self.cx + self.by * (y - self.cy)) / (1.0 - self.bx)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray | bool:
        if self.ellipse is not None:
            a, b, angle = self.ellipse
            dx, dy = x - self.cx, y - self.cy
            u = dx * math.cos(angle) + dy * math.sin(angle)
            v = -dx * math.sin(angle) + dy * math.cos(angle)
            return (u / a) ** 2 + (v / b) ** 2 <= 1.0
        if self.polygon is not None:
            inside = np.zeros(np.broadcast_shapes(np.shape(x), np.shape(y)), dtype=bool)
            vertices = self.polygon
            for (x1, y1), (x2, y2) in zip(vertices, np.roll(vertices, 1, axis=0)):
                if y1 == y2:
                    continue
                crosses = (y1 > y) != (y2 > y)
                inside ^= crosses & (x < x1 + (y - y1) * (x2 - x1) / (y2 - y1))
            return inside
        return True


def _plane(
    rng: np.random.Generator, lo: float, hi: float, half_w: float, half_h: float, max_slope: float
) -> tuple[float, float, float, float]:
    """(d0, bx, by, slack) with ``lo <= d <= hi`` over a box of the given half-sizes."""
    d0 = rng.uniform(lo, hi)
    slack = 0.0 if rng.random() < 0.35 else rng.uniform(0.0, 1.0) * min(d0 - lo, hi - d0)
    share = rng.uniform(0.0, 1.0)
    bx = min(share * slack / half_w, max_slope) * rng.choice((-1.0, 1.0))
    by = min((1.0 - share) * slack / half_h, max_slope) * rng.choice((-1.0, 1.0))
    return d0, bx, by, abs(bx) * half_w + abs(by) * half_h


def _scene(rng: np.random.Generator, config: SyntheticConfig) -> list[_Layer]:
    """Background first, then the objects (their order does not matter: depth decides)."""
    h, w, max_disp = config.height, config.width, config.resolved_max_disp
    weak, rep, slant, cell = config.weak_texture, config.repetitive, config.slant, config.texture_cell
    d0, bx, by, slack = _plane(rng, 0.0, 0.35 * max_disp, w / 2, h / 2, 0.2 * slant)
    # The right view looks up to max_disp pixels right of the left frame.
    texture = random_texture(rng, h, w + int(math.ceil(max_disp)) + 4, weak, rep, cell)
    layers = [_Layer(d0, bx, by, w / 2, h / 2, max(h, w), slack, texture, (0, 0))]
    short = min(h, w)
    for _ in range(int(rng.integers(config.min_objects, config.max_objects + 1))):
        radius = rng.uniform(0.1, 0.4) * short
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        d0, bx, by, slack = _plane(rng, 0.25 * max_disp, max_disp, radius, radius, 0.3 * slant)
        size = int(math.ceil(2 * radius)) + 6
        origin = (int(math.floor(cx - radius)) - 2, int(math.floor(cy - radius)) - 2)
        shape: dict[str, Any] = {}
        if rng.random() < 0.4:
            shape["ellipse"] = (radius, radius * rng.uniform(0.35, 1.0), rng.uniform(0, np.pi))
        else:
            n = int(rng.integers(3, 9))
            angles = np.sort(rng.uniform(0, 2 * np.pi, n))
            radii = radius * rng.uniform(0.55, 1.0, n)
            shape["polygon"] = np.stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)], axis=1)
        layers.append(_Layer(d0, bx, by, cx, cy, radius, slack, random_texture(rng, size, size, weak, rep, cell), origin, **shape))
    return layers


def _rows(layer: _Layer, h: int) -> tuple[int, int]:
    return max(0, int(math.floor(layer.cy - layer.radius))), min(h, int(math.ceil(layer.cy + layer.radius)) + 1)


def _right_cols(layer: _Layer, w: int) -> tuple[int, int]:
    """Right-view columns the layer can reach: its box shifted by its disparity range."""
    lo = int(math.floor(layer.cx - layer.radius - layer.d0 - layer.slack)) - 1
    hi = int(math.ceil(layer.cx + layer.radius - layer.d0 + layer.slack)) + 2
    return max(0, lo), min(w, hi)


def _sample_texture(layer: _Layer, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    map_x = np.ascontiguousarray(x - layer.origin[0], dtype=np.float32)
    map_y = np.ascontiguousarray(np.broadcast_to(y - layer.origin[1], map_x.shape), dtype=np.float32)
    return cv2.remap(layer.texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101)


def _render_left(layers: list[_Layer], h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    background = layers[0]
    ys, xs = pixel_grid(h, w)
    image = background.texture[:h, :w].copy()
    disparity = background.disparity(xs, ys).astype(np.float32)
    for layer in layers[1:]:
        y0, y1 = _rows(layer, h)
        x0, x1 = max(0, int(math.floor(layer.cx - layer.radius))), min(w, int(math.ceil(layer.cx + layer.radius)) + 1)
        if y0 >= y1 or x0 >= x1:
            continue
        x, y = xs[y0:y1, x0:x1], ys[y0:y1, x0:x1]
        d = layer.disparity(x, y)
        wins = layer.contains(x, y) & (d > disparity[y0:y1, x0:x1])
        ty, tx = y0 - layer.origin[1], x0 - layer.origin[0]
        patch = layer.texture[ty:ty + (y1 - y0), tx:tx + (x1 - x0)]
        image[y0:y1, x0:x1][wins] = patch[wins]
        disparity[y0:y1, x0:x1][wins] = d[wins]
    return image, disparity


def _render_right(layers: list[_Layer], h: int, w: int) -> np.ndarray:
    background = layers[0]
    ys, xs = pixel_grid(h, w)
    x_left = background.left_x(xs, ys)
    image = _sample_texture(background, x_left, ys)
    depth = background.disparity(x_left, ys)
    for layer in layers[1:]:
        (y0, y1), (x0, x1) = _rows(layer, h), _right_cols(layer, w)
        if y0 >= y1 or x0 >= x1:
            continue
        y = ys[y0:y1, x0:x1]
        x_left = layer.left_x(xs[y0:y1, x0:x1], y)
        d = layer.disparity(x_left, y)
        wins = layer.contains(x_left, y) & (d > depth[y0:y1, x0:x1])
        if wins.any():
            image[y0:y1, x0:x1][wins] = _sample_texture(layer, x_left, y)[wins]
            depth[y0:y1, x0:x1][wins] = d[wins]
    return image


def _visible_in_right(layers: list[_Layer], disparity: np.ndarray, max_disp: float) -> np.ndarray:
    """Left pixels whose surface point is inside the right frame and nearest there."""
    h, w = disparity.shape
    ys, xs = pixel_grid(h, w)
    x_right = xs - disparity
    hidden = (x_right < 0) | (x_right > w - 1)
    for layer in layers:
        (y0, y1), (r0, r1) = _rows(layer, h), _right_cols(layer, w)
        # Left pixels that land in the layer's right-view columns lie up to max_disp further right.
        x0, x1 = r0, min(w, r1 + int(math.ceil(max_disp)) + 1)
        if y0 >= y1 or x0 >= x1:
            continue
        y, d_here = ys[y0:y1, x0:x1], disparity[y0:y1, x0:x1]
        x_left = layer.left_x(x_right[y0:y1, x0:x1], y)
        in_front = layer.contains(x_left, y) & (layer.disparity(x_left, y) > d_here + _EPS_DISP)
        hidden[y0:y1, x0:x1] |= in_front
    return ~hidden


def generate_sample(
    index: int, seed: int = 0, config: SyntheticConfig = SyntheticConfig(), split: Split = "train"
) -> StereoSample:
    """Synthetic sample ``index``, identical for the same ``(index, seed, split, config)``.

    >>> s = generate_sample(0, config=SyntheticConfig(height=128, width=256))
    >>> s.left.shape, s.disparity.shape, bool(s.valid.all())
    ((128, 256, 3), (128, 256), True)
    """
    check_split(split)
    if index < 0 or seed < 0:
        raise ValueError(f"index and seed must be non-negative, got {index}, {seed}")
    stream = _STREAMS[split]
    rng = np.random.default_rng([seed, stream, index])
    h, w = config.height, config.width
    layers = _scene(rng, config)
    left, disparity = _render_left(layers, h, w)
    right = _render_right(layers, h, w)
    nonocc = _visible_in_right(layers, disparity, config.resolved_max_disp)
    if config.photometric:
        camera_rng = np.random.default_rng([seed, stream, index, 1])
        strength = float(config.photometric)
        left, right = photometric_change(left, camera_rng, strength), photometric_change(right, camera_rng, strength)
    return StereoSample(
        left=left, right=right, disparity=disparity, valid=np.ones((h, w), dtype=bool), nonocc=nonocc,
        name=f"synthetic/{split if split != 'all' else 'train'}/seed{seed}/{index:06d}",
    )


class SyntheticStereo(Dataset):
    """``count`` generated samples; "val" draws from a different stream than "train"/"all".

    With ``stages`` (one config per training round, see :data:`PRESETS`), :meth:`for_round`
    gives the samples of a round: a curriculum. Indexing the data set itself gives the last
    stage, the one a model is validated on.

    >>> data = SyntheticStereo(count=8, config=SyntheticConfig(height=128, width=256))
    >>> len(data), data[3].name
    (8, 'synthetic/train/seed0/000003')
    """

    def __init__(
        self,
        count: int | None = None,
        split: Split = "train",
        seed: int = 0,
        config: SyntheticConfig = SyntheticConfig(),
        transform: Transform | None = None,
        stages: tuple[SyntheticConfig, ...] = (),
    ) -> None:
        self.split = check_split(split)
        self.stages = tuple(stages)
        if self.stages:
            config = self.stages[-1]
        self.count = DEFAULT_COUNTS[split] if count is None else int(count)
        if self.count < 1:
            raise ValueError(f"count must be positive, got {self.count}")
        self.seed, self.config, self.transform = seed, config, transform

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, index: int) -> Any:
        if not 0 <= index < self.count:
            raise IndexError(f"synthetic index {index} out of range for {self.count} samples")
        sample = generate_sample(index, self.seed, self.config, self.split)
        return sample if self.transform is None else self.transform(sample)

    def for_round(self, round_index: int) -> SyntheticStereo:
        """The samples of training round ``round_index`` (0-based): its stage, or the last one."""
        if not self.stages:
            return self
        config = self.stages[min(round_index, len(self.stages) - 1)]
        return SyntheticStereo(self.count, self.split, self.seed, config, self.transform)


#: Named kinds of generated scenes: one stage per training round (the last one repeats, and is the one
#: validated on). ``disp`` is the largest disparity as a fraction of the width (None: min(W/4, 64) px);
#: every other key is a :class:`SyntheticConfig` field.
PRESETS: dict[str, tuple[dict[str, Any], ...]] = {
    # FlyingThings3D-like in every round: 3-8 objects, disparities up to W/4 (at most 64), photometric change
    "flyingthings": ({},),
    # the easiest stereo task: 1-2 fronto-parallel objects, noise textures, W/8, identical cameras
    "sanity": ({"min_objects": 1, "max_objects": 2, "disp": 1 / 8, "photometric": 0.0, "weak_texture": 0.0,
                "repetitive": 0.0, "slant": 0.0},),
    # the default: easy scenes first, harder ones in later rounds (set from benchmarks/bench_learning_curves.py)
    "default": (
        # round 1: learn to match on the easiest scenes (fronto-parallel, noise textures, identical cameras)
        {"min_objects": 1, "max_objects": 2, "photometric": 0.0, "weak_texture": 0.0, "repetitive": 0.0, "slant": 0.0},
        {"min_objects": 1, "max_objects": 3, "photometric": 0.25, "weak_texture": 0.25, "repetitive": 0.25, "slant": 0.5},
        {"min_objects": 2, "max_objects": 4, "photometric": 0.5, "weak_texture": 0.5, "repetitive": 0.5, "slant": 1.0},
        # round 4, and validation: slanted surfaces, occlusions, some weak and repetitive texture, full camera differences;
        # weakly textured surfaces at a quarter of the FlyingThings-like rate: one trained FADNet-T scores 0.58x the
        # constant guess on these scenes with them at half that rate, 0.49x without them (the README's study)
        {"min_objects": 2, "max_objects": 5, "photometric": 1.0, "weak_texture": 0.25, "repetitive": 0.5, "slant": 1.0},
    ),
}
DEFAULT_PRESET = "default"


def synthetic_stages(name: str, height: int, width: int, **overrides: Any) -> tuple[SyntheticConfig, ...]:
    """The stages of preset ``name`` at ``height x width``; ``overrides`` (config fields) apply to all."""
    if name not in PRESETS:
        raise ValueError(f"unknown synthetic preset {name!r}; known: {', '.join(PRESETS)}")
    stages = []
    for stage in PRESETS[name]:
        fields = dict(stage)
        fraction = fields.pop("disp", None)
        if fraction is not None:
            fields["max_disp"] = float(fraction * width)
        stages.append(SyntheticConfig(height=height, width=width, **{**fields, **overrides}))
    return tuple(stages)


def synthetic_preset(name: str, height: int, width: int, **overrides: Any) -> SyntheticConfig:
    """The last stage of preset ``name`` (the one validated on) at ``height x width``."""
    return synthetic_stages(name, height, width, **overrides)[-1]
