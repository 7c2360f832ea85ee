"""Turning a :class:`StereoSample` into the tensors a network trains or is evaluated on.

* :class:`TrainTransform`: random crop to ``(h, w)``, colour jitter (brightness, contrast,
  saturation, hue, gamma; the same parameters for both views unless ``independent``), then
  :func:`to_tensors`. This follows the FADNet++ training pipeline (random crop + ImageNet
  normalisation) with the colour augmentation that stereo fine-tuning commonly adds.
* :class:`EvalTransform`: brings any size to multiples of 64. ``mode="pad"`` (default) pads
  bottom and right, as :class:`~fadnet_nas.model.padding.InputPadder` does, so every pixel
  keeps its coordinates and the padding is simply not ``valid``. ``mode="resize"`` resizes
  instead and multiplies disparities by the width factor.
* :func:`to_tensors`: images ``x / 255`` normalised with ImageNet mean and std, as CHW
  float32; ``disparity`` ``1xHxW`` float32; ``valid`` and ``nonocc`` ``1xHxW`` bool, where
  ``nonocc`` equals ``valid`` when the data set has no occlusion mask. The dict collates with
  torch's default ``collate_fn`` (``name`` becomes a list of strings).

Random numbers come from torch's generator, which ``DataLoader`` seeds differently in each
worker, so crops differ between workers and ``torch.manual_seed`` makes a run repeatable.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
import torch

from ..spec.size import SIZE_MULTIPLE
from .sample import StereoSample

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


_MEAN = np.asarray(IMAGENET_MEAN, dtype=np.float32)
_STD = np.asarray(IMAGENET_STD, dtype=np.float32)
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
_RGB_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=np.float32)
_YIQ_TO_RGB = np.linalg.inv(_RGB_TO_YIQ).astype(np.float32)


def _uniform(low: float, high: float, generator: torch.Generator | None) -> float:
    return float(torch.empty(()).uniform_(low, high, generator=generator))


def _randint(high_inclusive: int, generator: torch.Generator | None) -> int:
    return int(torch.randint(0, high_inclusive + 1, (), generator=generator))


def normalize_image(image: np.ndarray) -> torch.Tensor:
    """RGB ``(H, W, 3)`` in 0..255 -> ImageNet-normalised ``(3, H, W)`` float32 tensor."""
    image = np.asarray(image, dtype=np.float32)
    if image.ndim != 3 or image.shape[2] != 3:  # what numpy's broadcast makes of it (one channel: three)
        return torch.from_numpy(np.ascontiguousarray(((image / 255.0 - _MEAN) / _STD).transpose(2, 0, 1)))
    out = np.empty((3, *image.shape[:2]), dtype=np.float32)
    for c, plane in enumerate(out):  # (x / 255 - mean) / std, written straight into the CHW planes
        np.divide(image[:, :, c], 255.0, out=plane)
        plane -= _MEAN[c]
        plane /= _STD[c]
    return torch.from_numpy(out)


def to_tensors(sample: StereoSample) -> dict[str, torch.Tensor | str]:
    """The collate-friendly dict of a sample, without any augmentation."""
    valid = np.asarray(sample.valid, dtype=bool)
    nonocc = valid if sample.nonocc is None else (np.asarray(sample.nonocc, dtype=bool) & valid)
    return {
        "left": normalize_image(sample.left),
        "right": normalize_image(sample.right),
        "disparity": torch.from_numpy(np.ascontiguousarray(sample.disparity, dtype=np.float32))[None],
        "valid": torch.from_numpy(np.ascontiguousarray(valid))[None],
        "nonocc": torch.from_numpy(np.ascontiguousarray(nonocc))[None],
        "name": sample.name,
    }


ArrayFn = Callable[[np.ndarray], np.ndarray]


def _map_arrays(sample: StereoSample, image_fn: ArrayFn, gt_fn: ArrayFn, mask_fn: ArrayFn,
                disparity_scale: float = 1.0) -> StereoSample:
    return StereoSample(
        left=image_fn(sample.left),
        right=image_fn(sample.right),
        disparity=gt_fn(sample.disparity) * np.float32(disparity_scale),
        valid=mask_fn(sample.valid),
        nonocc=None if sample.nonocc is None else mask_fn(sample.nonocc),
        name=sample.name,
    )


def pad_sample(sample: StereoSample, pad_bottom: int, pad_right: int) -> StereoSample:
    """Pad on the bottom/right: images replicate their edge, ground truth is invalid there."""
    if pad_bottom == 0 and pad_right == 0:
        return sample
    widths = ((0, pad_bottom), (0, pad_right))
    return _map_arrays(
        sample,
        lambda im: np.pad(im, widths + ((0, 0),), mode="edge"),
        lambda d: np.pad(d, widths),
        lambda m: np.pad(m, widths),
    )


def crop_sample(sample: StereoSample, top: int, left: int, height: int, width: int) -> StereoSample:
    """The ``height x width`` window at ``(top, left)`` of every array in ``sample``."""
    window = (slice(top, top + height), slice(left, left + width))

    def take(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(array[window])

    return _map_arrays(sample, take, take, take)


def resize_sample(sample: StereoSample, height: int, width: int) -> StereoSample:
    """Resize to ``height x width``; disparities are multiplied by the width factor.

    Ground truth and masks use nearest-neighbour sampling so that invalid pixels (0) are
    never blended into valid ones.
    """
    h, w = sample.shape
    if (h, w) == (height, width):
        return sample
    size = (width, height)
    return _map_arrays(
        sample,
        lambda im: cv2.resize(im, size, interpolation=cv2.INTER_LINEAR),
        lambda d: cv2.resize(d, size, interpolation=cv2.INTER_NEAREST),
        lambda m: cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool),
        disparity_scale=width / w,
    )


@dataclass(frozen=True)
class ColorJitter:
    """Random photometric change of RGB 0..255 images.

    Brightness, contrast and saturation factors are drawn from ``[1 - x, 1 + x]``; ``hue``
    rotates the chroma by up to ``hue`` of a full turn (in YIQ space); ``gamma`` is drawn
    from the given range. ``independent=True`` draws separate parameters per view, which
    teaches robustness to cameras that differ; the default applies the same change to both.
    """

    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    hue: float = 0.05
    gamma: tuple[float, float] = (0.8, 1.2)
    independent: bool = False

    def _draw(self, generator: torch.Generator | None) -> tuple[float, float, float, float, float]:
        return (
            _uniform(1 - self.brightness, 1 + self.brightness, generator),
            _uniform(1 - self.contrast, 1 + self.contrast, generator),
            _uniform(1 - self.saturation, 1 + self.saturation, generator),
            _uniform(-self.hue, self.hue, generator),
            _uniform(self.gamma[0], self.gamma[1], generator),
        )

    @staticmethod
    def _apply(image: np.ndarray, params: tuple[float, float, float, float, float]) -> np.ndarray:
        brightness, contrast, saturation, hue, gamma = params
        x = np.asarray(image, dtype=np.float32) * np.float32(brightness / 255.0)
        mean = float((x @ _LUMA).mean())
        x -= mean  # (x - mean) * contrast + mean, in place
        x *= np.float32(contrast)
        x += np.float32(mean)
        # Saturation and hue are one linear map in YIQ: scale and rotate the (I, Q) chroma.
        angle = 2 * np.pi * hue
        c, s = np.cos(angle) * saturation, np.sin(angle) * saturation
        chroma = np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float32)
        x = x @ (_YIQ_TO_RGB @ chroma @ _RGB_TO_YIQ).T.astype(np.float32)
        np.clip(x, 0.0, 1.0, out=x)  # clip(x, 0, 1) ** gamma * 255, in place
        np.power(x, np.float32(gamma), out=x)
        x *= 255.0
        return x

    def __call__(
        self, left: np.ndarray, right: np.ndarray, generator: torch.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        params = self._draw(generator)
        right_params = self._draw(generator) if self.independent else params
        return self._apply(left, params), self._apply(right, right_params)


@dataclass(frozen=True)
class TrainTransform:
    """Random crop to ``crop_size = (h, w)``, optional colour jitter, then :func:`to_tensors`.

    Images smaller than the crop are first padded (bottom/right, ground truth invalid there).
    Leave ``generator`` unset inside ``DataLoader`` workers: a shared generator would be
    copied into every worker and repeat the same crops.

    >>> transform = TrainTransform((256, 512))
    >>> # SceneFlowDataset(root, "train", transform=transform)[0]["left"].shape == (3, 256, 512)
    """

    crop_size: tuple[int, int]
    jitter: ColorJitter | None = field(default_factory=ColorJitter)
    generator: torch.Generator | None = None

    def __post_init__(self) -> None:
        if min(self.crop_size) < 1:
            raise ValueError(f"crop_size must be positive, got {self.crop_size}")

    def __call__(self, sample: StereoSample) -> dict[str, torch.Tensor | str]:
        crop_h, crop_w = self.crop_size
        h, w = sample.shape
        sample = pad_sample(sample, max(0, crop_h - h), max(0, crop_w - w))
        h, w = sample.shape
        top, left = _randint(h - crop_h, self.generator), _randint(w - crop_w, self.generator)
        sample = crop_sample(sample, top, left, crop_h, crop_w)
        if self.jitter is not None:
            sample.left, sample.right = self.jitter(sample.left, sample.right, self.generator)
        return to_tensors(sample)


@dataclass(frozen=True)
class EvalTransform:
    """Make height and width multiples of ``multiple``: pad (default) or resize; see module doc."""

    multiple: int = SIZE_MULTIPLE
    mode: Literal["pad", "resize"] = "pad"

    def __post_init__(self) -> None:
        if self.mode not in ("pad", "resize"):
            raise ValueError(f"mode must be 'pad' or 'resize', got {self.mode!r}")
        if self.multiple < 1:
            raise ValueError(f"multiple must be positive, got {self.multiple}")

    def __call__(self, sample: StereoSample) -> dict[str, torch.Tensor | str]:
        h, w = sample.shape
        m = self.multiple
        if self.mode == "pad":
            sample = pad_sample(sample, (-h) % m, (-w) % m)
        else:
            sample = resize_sample(sample, max(m, round(h / m) * m), max(m, round(w / m) * m))
        return to_tensors(sample)
