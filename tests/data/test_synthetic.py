"""The embedded synthetic data: geometry consistent with the ground truth, determinism, the
preview CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from fadnet_nas.data import StereoSample, SyntheticConfig, SyntheticStereo, build_dataset, generate_sample
from fadnet_nas.data.synthetic import synthetic_preset

SMALL = SyntheticConfig(height=128, width=256)
CLEAN = SyntheticConfig(height=128, width=256, photometric=False)
REPO = Path(__file__).resolve().parents[1]


def warp_right_to_left(right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """left_hat(x, y) = right(x - d, y), bilinear, with torch grid_sample on pixel coordinates."""
    h, w = disparity.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    x_src = xs - torch.from_numpy(disparity)
    grid = torch.stack([2 * x_src / (w - 1) - 1, 2 * ys / (h - 1) - 1], dim=-1)[None]
    image = torch.from_numpy(right).permute(2, 0, 1)[None]
    return torch.nn.functional.grid_sample(image, grid, mode="bilinear", align_corners=True)[0].permute(1, 2, 0).numpy()


def away_from_borders(sample: StereoSample, margin_px: int = 2) -> np.ndarray:
    """Non-occluded pixels at least ``margin_px`` from any disparity discontinuity or occlusion."""
    d = sample.disparity
    jump = np.zeros(d.shape, dtype=np.uint8)
    jump[:, 1:] |= np.abs(np.diff(d, axis=1)) > 0.5
    jump[1:, :] |= np.abs(np.diff(d, axis=0)) > 0.5
    kernel = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
    near_edge = cv2.dilate(jump, kernel) > 0
    interior = cv2.erode(sample.nonocc.astype(np.uint8), kernel) > 0
    return interior & ~near_edge


def test_sample_structure_and_ranges() -> None:
    s = generate_sample(0, config=SMALL)
    assert s.left.shape == s.right.shape == (128, 256, 3)
    assert s.left.dtype == s.right.dtype == s.disparity.dtype == np.float32
    assert s.valid.dtype == s.nonocc.dtype == bool and s.valid.all()
    assert 0.0 <= s.left.min() and s.left.max() <= 255.0
    assert 0.0 <= s.disparity.min() and s.disparity.max() <= SMALL.resolved_max_disp == 64.0
    # Pixels at the left border whose match falls outside the right view are never visible.
    assert not s.nonocc[s.disparity > np.arange(256)[None, :]].any()


@pytest.mark.parametrize("index", range(6))
def test_right_view_warped_by_gt_reproduces_left_on_nonoccluded_pixels(index: int) -> None:
    s = generate_sample(index, config=CLEAN)
    error = np.abs(warp_right_to_left(s.right, s.disparity) - s.left).mean(axis=-1)
    good = away_from_borders(s)
    assert good.mean() > 0.5
    # Only texture interpolation remains: well under one grey level on average.
    assert error[good].mean() < 1.5
    assert np.percentile(error[good], 95) < 4.0
    # Occluded pixels (inside the right frame) see another surface there.
    hidden = ~s.nonocc & (np.arange(256)[None, :] >= s.disparity + 1)
    if hidden.sum() > 100:
        assert error[hidden].mean() > 5 * error[good].mean() + 5.0


def test_nearer_surface_hides_the_farther_one() -> None:
    # A far pixel just left of a near surface that continues for more than the disparity
    # difference must be hidden in the right view (the near surface lands on its match),
    # while the near surface itself stays visible.
    far, near = [], []
    for index in range(4):
        s = generate_sample(index, config=CLEAN)
        d = s.disparity
        for y, x in zip(*np.nonzero(np.diff(d, axis=1) > 2.0)):
            width = int(np.ceil(d[y, x + 1] - d[y, x])) + 2
            run = d[y, x + 1 : x + 1 + width]
            if d[y, x] + 1 <= x and len(run) == width and np.abs(run - d[y, x + 1]).max() < 1.0:
                far.append(s.nonocc[y, x])
                near.append(s.nonocc[y, x + 1])
    assert len(far) > 50
    assert np.mean(far) < 0.05
    assert np.mean(near) > 0.9


def test_deterministic_per_index_and_seed() -> None:
    a, b = generate_sample(5, seed=3, config=SMALL), generate_sample(5, seed=3, config=SMALL)
    for key in ("left", "right", "disparity", "nonocc"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.disparity, generate_sample(5, seed=4, config=SMALL).disparity)
    assert not np.array_equal(a.left, generate_sample(6, seed=3, config=SMALL).left)
    assert not np.array_equal(a.left, generate_sample(5, seed=3, config=SMALL, split="val").left)


def test_photometric_changes_keep_the_scene() -> None:
    noisy, clean = generate_sample(2, config=SMALL), generate_sample(2, config=CLEAN)
    np.testing.assert_array_equal(noisy.disparity, clean.disparity)
    assert not np.array_equal(noisy.left, clean.left)
    assert np.abs(noisy.left - clean.left).mean() > 1.0


def test_textures_include_weakly_textured_regions() -> None:
    # Local standard deviation in 9x9 windows: some places nearly flat, others strongly textured.
    stds = []
    for i in range(12):
        grey = generate_sample(i, config=CLEAN).left.mean(-1)
        mean = cv2.blur(grey, (9, 9))
        stds.append(np.sqrt(np.maximum(cv2.blur(grey * grey, (9, 9)) - mean * mean, 0)))
    local = np.concatenate([s.ravel() for s in stds])
    assert (local < 1.0).mean() > 0.02
    assert (local > 10.0).mean() > 0.2


def test_dataset_and_registry() -> None:
    data = SyntheticStereo(count=3, config=SMALL)
    assert len(data) == 3 and data[2].name == "synthetic/train/seed0/000002"
    with pytest.raises(IndexError):
        data[3]
    mixed = build_dataset("synthetic:2,synthetic", "val", synthetic=SMALL)  # the size; the preset sets the content
    assert len(mixed) == 2 + 100
    default = synthetic_preset("default", 128, 256)
    np.testing.assert_array_equal(mixed[0].left, generate_sample(0, config=default, split="val").left)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fadnet_nas.data", *args], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_preview_cli_writes_pngs(tmp_path: Path) -> None:
    out = tmp_path / "preview"
    result = run_cli("preview", "--out", str(out), "--count", "2", "--height", "64", "--width", "128", "--seed", "1")
    assert result.returncode == 0, result.stderr
    for index in range(2):
        for part in ("left", "right", "disparity"):
            image = cv2.imread(str(out / f"{index:04d}_{part}.png"))
            assert image is not None and image.shape == (64, 128, 3)


def test_preview_cli_bad_out_is_one_line_exit_2(tmp_path: Path) -> None:
    existing_file = tmp_path / "file.txt"
    existing_file.write_text("x")
    result = run_cli("preview", "--out", str(existing_file), "--count", "1", "--height", "32", "--width", "64")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(existing_file) in lines[0]
    assert "Traceback" not in result.stderr


def test_preview_cli_help_documents_defaults() -> None:
    result = run_cli("preview", "--help")
    assert result.returncode == 0
    for option in ("--out", "--count", "--height", "--width", "--seed", "--data"):
        assert option in result.stdout
    text = " ".join(result.stdout.split())  # (the ranges shown beside the defaults move the line breaks)
    assert "[an integer >= 1] (default: 4)" in text and "(default: 512)" in text


def test_the_difficulty_knobs_at_one_give_the_flyingthings_samples_and_zero_photometric_the_clean_views() -> None:
    legacy = synthetic_preset("flyingthings", 128, 256)
    assert legacy == SMALL
    knobs = SyntheticConfig(128, 256, photometric=1.0, weak_texture=1.0, repetitive=1.0, slant=1.0)
    a, b = generate_sample(3, config=SMALL), generate_sample(3, config=knobs)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right) and np.array_equal(a.disparity, b.disparity)
    clean, zero = generate_sample(3, config=CLEAN), generate_sample(3, config=SyntheticConfig(128, 256, photometric=0.0))
    assert np.array_equal(clean.left, zero.left)
    with pytest.raises(ValueError, match="slant must be in"):
        SyntheticConfig(64, 128, slant=-1)


def test_fewer_weak_and_repetitive_textures_and_no_slant_when_asked() -> None:
    def weak_area(config: SyntheticConfig) -> float:
        shares = []
        for i in range(6):
            s = generate_sample(i, config=config)
            gradient = np.abs(np.diff(s.left.mean(axis=2), axis=1))
            shares.append(float((cv2.blur(gradient, (9, 9)) < 0.3).mean()))
        return float(np.mean(shares))

    easy = SyntheticConfig(128, 256, weak_texture=0.0, repetitive=0.0, slant=0.0, photometric=0.0)
    assert weak_area(easy) < 0.5 * weak_area(SyntheticConfig(128, 256, weak_texture=2.0, photometric=0.0))
    for i in range(6):
        # fronto-parallel surfaces: every surface has one disparity, so the map takes few values
        assert len(np.unique(np.round(generate_sample(i, config=easy).disparity, 3))) <= 9


def test_the_default_preset_is_a_curriculum_and_the_data_set_validates_on_its_last_stage() -> None:
    from fadnet_nas.data.synthetic import PRESETS, synthetic_stages

    stages = synthetic_stages("default", 128, 256)
    assert len(stages) == len(PRESETS["default"]) >= 2
    assert stages[0].photometric < stages[-1].photometric and stages[0].max_objects <= stages[-1].max_objects
    train = build_dataset("synthetic:4", "train", synthetic=SyntheticConfig(128, 256))
    assert train.config == stages[-1]
    assert [train.for_round(r).config for r in range(6)] == [*stages, *[stages[-1]] * (6 - len(stages))]
    first = train.for_round(0)[1]
    assert np.array_equal(first.left, generate_sample(1, config=stages[0]).left)
    legacy = build_dataset("synthetic-flyingthings:4", "train", synthetic=SyntheticConfig(128, 256))
    assert legacy.for_round(0).config == SMALL and np.array_equal(legacy[2].left, generate_sample(2, config=SMALL).left)


def test_texture_cell_sets_the_finest_feature_of_noise_textures() -> None:
    from fadnet_nas.data.textures import random_texture

    def fine_energy(min_cell: int) -> float:
        # the energy an 8x8 average (a 1/8 downsampling) loses, over noise textures of many seeds
        shares = []
        for seed in range(8):
            image = random_texture(np.random.default_rng(seed), 128, 256, weak=0.0, repetitive=0.0, min_cell=min_cell)
            gray = image.mean(axis=2)
            shares.append(float(np.mean((gray - cv2.blur(gray, (8, 8))) ** 2)))
        return float(np.mean(shares))

    assert fine_energy(8) < 0.5 * fine_energy(2)
    # the config passes it through to every surface; the default draws the same samples as before the knob existed
    coarse = SyntheticConfig(128, 256, texture_cell=8)
    assert not np.array_equal(generate_sample(2, config=coarse).left, generate_sample(2, config=SMALL).left)
    assert np.array_equal(generate_sample(2, config=SyntheticConfig(128, 256, texture_cell=2)).left,
                          generate_sample(2, config=SMALL).left)
    with pytest.raises(ValueError, match="texture_cell must be in"):
        SyntheticConfig(64, 128, texture_cell=1)
