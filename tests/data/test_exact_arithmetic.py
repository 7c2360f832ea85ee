"""The data pipeline's in-place, channel-at-a-time arithmetic computes, to the bit, the plain numpy expressions it
replaced (a batch's making is a quarter of a FADNet-T training step; the samples of a seed must not move)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fadnet_nas.data import ColorJitter
from fadnet_nas.data.textures import photometric_change, pixel_grid, random_texture
from fadnet_nas.data.transforms import _LUMA, _RGB_TO_YIQ, _YIQ_TO_RGB, IMAGENET_MEAN, IMAGENET_STD, normalize_image

MEAN = np.asarray(IMAGENET_MEAN, dtype=np.float32)
STD = np.asarray(IMAGENET_STD, dtype=np.float32)


def image(seed: int, shape: tuple[int, ...] = (37, 53, 3), dtype: type = np.float32) -> np.ndarray:
    return (np.random.default_rng(seed).random(shape) * 255).astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.uint8, np.float64])
def test_normalising_an_image_is_the_written_out_expression_to_the_bit(dtype: type) -> None:
    x = image(0, dtype=dtype)
    expected = np.ascontiguousarray(((np.asarray(x, np.float32) / 255.0 - MEAN) / STD).transpose(2, 0, 1))
    got = normalize_image(x)
    assert got.dtype == torch.float32 and got.is_contiguous() and np.array_equal(got.numpy(), expected)
    # one channel broadcasts to three, as the expression does
    one = image(1, (5, 7, 1))
    assert np.array_equal(normalize_image(one).numpy(), ((one / 255.0 - MEAN) / STD).transpose(2, 0, 1))


@pytest.mark.parametrize("strength", [1.0, 0.25])
def test_the_photometric_change_is_the_written_out_expression_to_the_bit(strength: float) -> None:
    x = image(2)
    got = photometric_change(x, np.random.default_rng(5), strength)
    rng = np.random.default_rng(5)  # the function's draws, in its order
    gain = rng.uniform(0.8, 1.2) * rng.uniform(0.97, 1.03, size=3)
    bias, gamma, noise_std = rng.uniform(-12.0, 12.0) / 255.0, rng.uniform(0.8, 1.25), rng.uniform(0.5, 2.5)
    if strength != 1.0:
        gain, bias, noise_std = 1.0 + strength * (gain - 1.0), strength * bias, strength * noise_std
        gamma = gamma**strength
    noise = (rng.random(x.shape, dtype=np.float32) - 0.5) * np.float32(math.sqrt(12.0) * noise_std)
    response = np.clip(x / 255.0 * gain.astype(np.float32) + bias, 0.0, 1.0) ** gamma
    expected = np.clip(255.0 * response + noise, 0.0, 255.0).astype(np.float32)
    assert got.dtype == np.float32 and np.array_equal(got, expected)
    assert np.array_equal(x, image(2))  # the input is left as it was


def test_the_colour_jitter_is_the_written_out_expression_to_the_bit() -> None:
    x = image(3)
    params = (1.1, 0.8, 1.2, 0.03, 0.9)
    got = ColorJitter._apply(x, params)
    brightness, contrast, saturation, hue, gamma = params
    y = x * np.float32(brightness / 255.0)
    mean = float((y @ _LUMA).mean())
    y = (y - mean) * np.float32(contrast) + np.float32(mean)
    c, s = np.cos(2 * np.pi * hue) * saturation, np.sin(2 * np.pi * hue) * saturation
    chroma = np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float32)
    y = y @ (_YIQ_TO_RGB @ chroma @ _RGB_TO_YIQ).T.astype(np.float32)
    expected = (np.clip(y, 0.0, 1.0) ** np.float32(gamma) * 255.0).astype(np.float32)
    assert got.dtype == np.float32 and np.array_equal(got, expected)
    assert np.array_equal(x, image(3))


@pytest.mark.parametrize("weak, repetitive", [(1.0, 1.0), (0.0, 2.0), (2.0, 0.0)])
def test_textures_are_the_broadcast_expression_to_the_bit(weak: float, repetitive: float) -> None:
    """``mean + pattern * contrast`` a channel at a time and the clip in place give the broadcast's values, for the
    float32 noise patterns and the float64 stripes alike: the texture function is re-run with numpy's broadcast."""
    import fadnet_nas.data.textures as textures

    def reference(rng: np.random.Generator, height: int, width: int, weak: float, repetitive: float, min_cell: int) -> np.ndarray:
        # the texture function's draws and expressions before the in-place rewrite (kept here as the reference)
        p = textures._KIND_P
        if weak != 1.0 or repetitive != 1.0:
            p = textures._KIND_P * np.array((1.0, repetitive, repetitive, weak))
            p[0] = max(0.0, 1.0 - p[1:].sum())
            p = p / p.sum()
        kind = rng.choice(textures._KINDS, p=p)
        if kind == "noise":
            pattern = textures._multiscale_noise(rng, height, width, min_cell)
        elif kind == "flat":
            pattern = 0.04 * textures._normalised(textures.smooth_noise(rng, height, width, 24))
        else:
            pattern = textures._waves(rng, height, width, checker=kind == "checker")
        if kind != "flat" and rng.random() < 0.3 * weak:
            keep = np.clip(2.0 * textures._normalised(textures.smooth_noise(rng, height, width, 32)) + 0.5, 0.0, 1.0)
            pattern = pattern * keep
        mean = rng.uniform(40.0, 215.0, size=3).astype(np.float32)
        tint = 0.6 + 0.4 * rng.uniform(-1.0, 1.0, size=3) ** 3
        contrast = (rng.uniform(25.0, 90.0) * tint).astype(np.float32)
        texture = mean + pattern[:, :, None] * contrast
        if rng.random() < 0.5:
            chroma = np.stack([textures.smooth_noise(rng, height, width, 32) for _ in range(3)], axis=-1)
            texture = texture + rng.uniform(4.0, 15.0) * chroma
        return np.clip(texture, 0.0, 255.0).astype(np.float32)

    for seed in range(24):
        got = random_texture(np.random.default_rng(seed), 29, 41, weak, repetitive, 2)
        expected = reference(np.random.default_rng(seed), 29, 41, weak, repetitive, 2)
        assert got.dtype == np.float32 and got.flags.c_contiguous and np.array_equal(got, expected), seed


def test_the_shared_pixel_grid_is_read_only_and_mgrid() -> None:
    ys, xs = pixel_grid(3, 4)
    expected_y, expected_x = np.mgrid[0:3, 0:4].astype(np.float32)
    assert np.array_equal(ys, expected_y) and np.array_equal(xs, expected_x) and xs.dtype == np.float32
    with pytest.raises(ValueError):
        xs[0, 0] = 1.0
