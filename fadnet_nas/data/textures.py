"""Procedural textures and per-view photometric changes for the synthetic stereo data.

Textures are float32 RGB rasters in 0..255 mixing noise at several scales, stripes and
checkers with soft or hard edges, and nearly flat patches, so that a network sees the range
of matching difficulty of FlyingThings3D: rich texture, repetitive patterns and weakly
textured regions. They are smooth at the one-pixel scale (finest noise cell 2 px) because
the right view samples them at sub-pixel positions.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

_NOISE_CELLS_PX = (2, 3, 4, 6, 8, 12, 16, 24, 32, 48)


@functools.lru_cache(maxsize=256)
def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """``(ys, xs)``: each pixel's row and column as float32 ``(height, width)`` arrays, read-only (shared
    between calls, as every sample of one size asks for the same grid)."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    ys.flags.writeable = xs.flags.writeable = False
    return ys, xs


def smooth_noise(rng: np.random.Generator, height: int, width: int, cell_px: int) -> np.ndarray:
    """Zero-mean noise with features about ``cell_px`` pixels wide (bicubic-upsampled grid)."""
    grid = rng.standard_normal((height // cell_px + 2, width // cell_px + 2), dtype=np.float32)
    # Upsampling to just one cell more than needed (a scale of about cell_px) keeps the cost
    # proportional to the output; the random crop offset hides the grid's phase.
    field = cv2.resize(grid, (width + cell_px, height + cell_px), interpolation=cv2.INTER_CUBIC)
    oy, ox = rng.integers(0, cell_px, size=2)
    return field[oy:oy + height, ox:ox + width]


def _normalised(pattern: np.ndarray) -> np.ndarray:
    return np.clip(pattern / (2.5 * float(pattern.std()) + 1e-6), -1.0, 1.0)


def _multiscale_noise(rng: np.random.Generator, height: int, width: int, min_cell: int = 2) -> np.ndarray:
    choices = [c for c in _NOISE_CELLS_PX if c >= min_cell] if min_cell > _NOISE_CELLS_PX[0] else _NOISE_CELLS_PX
    cells = rng.choice(choices, size=min(len(choices), int(rng.integers(2, 5))), replace=False)
    pattern = sum(rng.uniform(0.3, 1.0) * smooth_noise(rng, height, width, int(c)) for c in cells)
    return _normalised(pattern)


def _waves(rng: np.random.Generator, height: int, width: int, checker: bool) -> np.ndarray:
    ys, xs = pixel_grid(height, width)
    angle = rng.uniform(0, np.pi)
    periods = rng.uniform(5.0, 24.0, size=2)
    u = xs * np.cos(angle) + ys * np.sin(angle)
    wave = np.sin(2 * np.pi * u / periods[0] + rng.uniform(0, 2 * np.pi))
    if checker:
        v = -xs * np.sin(angle) + ys * np.cos(angle)
        wave = wave * np.sin(2 * np.pi * v / periods[1] + rng.uniform(0, 2 * np.pi))
    # tanh(k sin(2 pi u / P)) has edges about P / (2 pi k) wide; keeping them >= 0.5 px keeps the
    # texture band-limited, so sub-pixel sampling in the right view does not alias.
    sharpness = rng.uniform(1.0, max(1.0, min(5.0, float(periods.min()) / np.pi)))
    pattern = np.tanh(sharpness * wave) / np.tanh(sharpness)
    # A little noise breaks the exact periodicity, as real stripes never repeat perfectly.
    return 0.8 * pattern + 0.2 * _multiscale_noise(rng, height, width)


_KINDS = ("noise", "stripes", "checker", "flat")
_KIND_P = np.array((0.5, 0.2, 0.12, 0.18))


def random_texture(rng: np.random.Generator, height: int, width: int, weak: float = 1.0,
                   repetitive: float = 1.0, min_cell: int = 2) -> np.ndarray:
    """A random float32 ``(height, width, 3)`` texture in 0..255.

    ``weak`` scales the chance of a weakly textured (nearly flat) surface and of weakly
    textured patches carved out of a textured one; ``repetitive`` the chance of stripes and
    checkers (ambiguous to match). 1.0 and 1.0 are the FlyingThings-like mix; noise takes up
    what the others leave. ``min_cell`` (pixels) is the finest feature of noise textures: 2 for
    the full mix; coarser noise survives a network's downsampling to its correlation scale.
    """
    p = _KIND_P
    if weak != 1.0 or repetitive != 1.0:
        p = _KIND_P * np.array((1.0, repetitive, repetitive, weak))
        p[0] = max(0.0, 1.0 - p[1:].sum())
        p = p / p.sum()
    kind = rng.choice(_KINDS, p=p)
    if kind == "noise":
        pattern = _multiscale_noise(rng, height, width, min_cell)
    elif kind == "flat":
        pattern = 0.04 * _normalised(smooth_noise(rng, height, width, 24))
    else:
        pattern = _waves(rng, height, width, checker=kind == "checker")
    if kind != "flat" and rng.random() < 0.3 * weak:
        # Carve weakly textured patches out of a textured surface.
        keep = np.clip(2.0 * _normalised(smooth_noise(rng, height, width, 32)) + 0.5, 0.0, 1.0)
        pattern = pattern * keep
    mean = rng.uniform(40.0, 215.0, size=3).astype(np.float32)
    tint = 0.6 + 0.4 * rng.uniform(-1.0, 1.0, size=3) ** 3
    contrast = (rng.uniform(25.0, 90.0) * tint).astype(np.float32)
    # mean + pattern * contrast, a channel at a time: numpy's broadcast over a last axis of 3 runs 5x slower
    texture = np.empty((height, width, 3), dtype=np.result_type(pattern, contrast))
    for c in range(3):
        np.multiply(pattern, contrast[c], out=texture[:, :, c])
        texture[:, :, c] += mean[c]
    if rng.random() < 0.5:
        chroma = np.stack([smooth_noise(rng, height, width, 32) for _ in range(3)], axis=-1)
        chroma *= rng.uniform(4.0, 15.0)
        texture += chroma
    # in place, then float32 (a stripe texture's pattern is float64): the values of clipping a copy
    return np.clip(texture, 0.0, 255.0, out=texture).astype(np.float32, copy=False)


def photometric_change(image: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """One camera's response: gain (slightly per channel), bias, gamma and sensor noise.

    ``strength`` scales every departure from the ideal camera (1.0: gain 0.8..1.2, bias ±12,
    gamma 0.8..1.25, noise 0.5..2.5 levels); the random draws are the same at any strength.
    """
    gain = rng.uniform(0.8, 1.2) * rng.uniform(0.97, 1.03, size=3)
    bias = rng.uniform(-12.0, 12.0) / 255.0
    gamma = rng.uniform(0.8, 1.25)
    # Uniform noise of the same standard deviation: a quarter of the cost of Gaussian samples.
    noise_std = rng.uniform(0.5, 2.5)
    if strength != 1.0:
        gain, bias, noise_std = 1.0 + strength * (gain - 1.0), strength * bias, strength * noise_std
        gamma = gamma**strength
    noise = rng.random(image.shape, dtype=np.float32)
    noise -= 0.5
    noise *= np.float32(math.sqrt(12.0) * noise_std)
    # the same float32 operations in the same order as written out, in one buffer (a sample's largest cost is
    # its passes over fresh arrays): clip(image / 255 * gain + bias, 0, 1) ** gamma * 255 + noise, clipped
    response = image / 255.0
    for c, channel_gain in enumerate(gain.astype(np.float32)):  # a channel at a time, as a broadcast over 3 is slow
        response[:, :, c] *= channel_gain
    response += bias
    np.clip(response, 0.0, 1.0, out=response)
    np.power(response, gamma, out=response)
    response *= 255.0
    response += noise
    return np.clip(response, 0.0, 255.0, out=response).astype(np.float32, copy=False)
