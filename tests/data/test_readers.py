"""The data set readers on tiny data sets written in each one's real on-disk format, the
``--data`` registry, and the train/eval transforms."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from fadnet_nas.data import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ColorJitter,
    CorruptSampleError,
    ETH3DDataset,
    EvalTransform,
    Kitti2012Dataset,
    Kitti2015Dataset,
    Middlebury2014Dataset,
    MiddleburyDataset,
    SceneFlowDataset,
    StereoSample,
    SyntheticConfig,
    TrainTransform,
    build_dataset,
    parse_data_spec,
    read_calibration,
    to_tensors,
    write_pfm,
)
from fadnet_nas.errors import DataError

H, W = 8, 12


# ---------------------------------------------------------------- writers of real formats


def write_rgb(path: Path, seed: int, size: tuple[int, int] = (H, W), grey: bool = False) -> np.ndarray:
    """An 8-bit PNG; returns the RGB content as written."""
    rgb = np.random.default_rng(seed).integers(0, 256, size=(*size, 3), dtype=np.uint8)
    if grey:
        rgb[:] = rgb[:, :, :1]
    path.parent.mkdir(parents=True, exist_ok=True)
    image = rgb[:, :, 0] if grey else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    assert cv2.imwrite(str(path), image)
    return rgb


def write_kitti_disparity(path: Path, disparity: np.ndarray) -> None:
    """KITTI format: uint16 PNG of disparity * 256, 0 = no ground truth."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.round(disparity * 256).astype(np.uint16))


def disparity_map(seed: int, size: tuple[int, int] = (H, W)) -> np.ndarray:
    # Multiples of 1/256 survive the KITTI encoding exactly.
    return np.random.default_rng(seed).integers(256, 256 * 40, size=size).astype(np.float32) / 256


def assert_one_line_naming(error: pytest.ExceptionInfo, path: Path) -> None:
    message = str(error.value)
    assert str(path) in message, message
    assert "\n" not in message


CALIB = """cam0=[1733.74 0 792.27; 0 1733.74 541.89; 0 0 1]
cam1=[1733.74 0 792.27; 0 1733.74 541.89; 0 0 1]
doffs=0
baseline=536.62
width=1920
height=1080
ndisp=170
isint=0
vmin=55
vmax=142
dyavg=0
dymax=0
"""


# ---------------------------------------------------------------- SceneFlow


def make_sceneflow(root: Path, pass_name: str = "cleanpass") -> dict[str, np.ndarray]:
    """Two FlyingThings3D TRAIN frames, one TEST frame, one Driving and one Monkaa frame."""
    frames = {
        "FlyingThings3D": ["TRAIN/A/0000/0006", "TRAIN/A/0000/0007", "TEST/B/0001/0010"],
        "Driving": ["15mm_focallength/scene_forwards/fast/0001"],
        "Monkaa": ["a_rain_of_stones_x2/0000"],
    }
    written = {}
    for i, (subset, items) in enumerate((s, f) for s, fs in frames.items() for f in fs):
        folder, frame = items.rsplit("/", 1)
        base = root / subset
        written[f"{subset}/{items}"] = write_rgb(base / f"frames_{pass_name}" / folder / "left" / f"{frame}.png", i)
        write_rgb(base / f"frames_{pass_name}" / folder / "right" / f"{frame}.png", 100 + i)
        write_pfm(base / "disparity" / folder / "left" / f"{frame}.pfm", disparity_map(i))
    return written


def test_sceneflow_splits_and_sample_content(tmp_path: Path) -> None:
    written = make_sceneflow(tmp_path)
    train = SceneFlowDataset(tmp_path, "train")
    val = SceneFlowDataset(tmp_path, "val")
    assert (len(train), len(val), len(SceneFlowDataset(tmp_path, "all"))) == (4, 1, 5)
    assert {Path(s.name).parts[0] for s in map(train.load, range(4))} == {"FlyingThings3D", "Driving", "Monkaa"}
    sample = val[0]
    assert isinstance(sample, StereoSample)
    assert sample.name == "FlyingThings3D/cleanpass/TEST/B/0001/0010"
    np.testing.assert_array_equal(sample.left, written["FlyingThings3D/TEST/B/0001/0010"].astype(np.float32))
    assert sample.left.dtype == np.float32 and sample.left.shape == (H, W, 3)
    np.testing.assert_allclose(sample.disparity, disparity_map(2))
    assert sample.valid.all() and sample.nonocc is None


def test_sceneflow_finalpass_and_missing_pieces(tmp_path: Path) -> None:
    make_sceneflow(tmp_path, "finalpass")
    assert len(SceneFlowDataset(tmp_path, "train", pass_name="finalpass")) == 4
    with pytest.raises(DataError, match="no such folder") as error:
        SceneFlowDataset(tmp_path, "train", pass_name="cleanpass")
    assert_one_line_naming(error, tmp_path / "FlyingThings3D" / "frames_cleanpass")
    missing = tmp_path / "Monkaa" / "disparity" / "a_rain_of_stones_x2" / "left" / "0000.pfm"
    missing.unlink()
    with pytest.raises(DataError, match="missing ground truth") as error:
        SceneFlowDataset(tmp_path, "train", pass_name="finalpass")
    assert_one_line_naming(error, missing)


def test_sceneflow_root_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError) as error:
        SceneFlowDataset(tmp_path / "absent")
    assert_one_line_naming(error, tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="none of the SceneFlow subsets") as error:
        SceneFlowDataset(tmp_path / "empty")
    assert_one_line_naming(error, tmp_path / "empty")


def test_sceneflow_corrupt_pfm_while_iterating(tmp_path: Path) -> None:
    make_sceneflow(tmp_path)
    pfm = tmp_path / "FlyingThings3D" / "disparity" / "TEST" / "B" / "0001" / "left" / "0010.pfm"
    pfm.write_bytes(pfm.read_bytes()[:40])
    with pytest.raises(CorruptSampleError, match="truncated") as error:
        SceneFlowDataset(tmp_path, "val")[0]
    assert_one_line_naming(error, pfm)
    assert error.value.path == str(pfm)


# ---------------------------------------------------------------- KITTI


KITTI_FOLDERS = {
    2015: ("image_2", "image_3", "disp_occ_0", "disp_noc_0", Kitti2015Dataset),
    2012: ("colored_0", "colored_1", "disp_occ", "disp_noc", Kitti2012Dataset),
}


def make_kitti(root: Path, edition: int, frames: int = 6) -> None:
    left, right, occ, noc, _ = KITTI_FOLDERS[edition]
    training = root / "training"
    for i in range(frames):
        name = f"{i:06d}_10.png"
        write_rgb(training / left / name, i)
        write_rgb(training / right / name, 50 + i)
        disparity = disparity_map(i)
        disparity[0, :] = 0.0  # no ground truth on the first row
        write_kitti_disparity(training / occ / name, disparity)
        occluded = disparity.copy()
        occluded[:, :3] = 0.0  # the first three columns are occluded
        write_kitti_disparity(training / noc / name, occluded)
    write_rgb(training / left / "000000_11.png", 99)  # the second frame of a pair has no ground truth


@pytest.mark.parametrize("edition", [2015, 2012])
def test_kitti_sample_decoding_and_every_fifth_frame_is_val(tmp_path: Path, edition: int) -> None:
    make_kitti(tmp_path, edition)
    cls = KITTI_FOLDERS[edition][-1]
    val, train = cls(tmp_path, "val"), cls(tmp_path, "train")
    assert [f.name for f in val.files] == ["000000_10", "000005_10"]
    assert len(train) == 4 and len(cls(tmp_path, "all")) == 6
    sample = train[0]
    assert sample.name == "000001_10"
    expected = disparity_map(1)
    expected[0, :] = 0.0
    np.testing.assert_array_equal(sample.disparity, expected)
    assert not sample.valid[0].any() and sample.valid[1:].all()
    assert not sample.nonocc[:, :3].any() and sample.nonocc[1:, 3:].all()
    # The training folder itself works as root, too.
    assert len(cls(tmp_path / "training", "val")) == 2


def test_kitti_val_list_file(tmp_path: Path) -> None:
    make_kitti(tmp_path, 2015)
    listing = tmp_path / "val.txt"
    listing.write_text("# held-out frames\n000002_10.png\n000003\n")
    assert [f.name for f in Kitti2015Dataset(tmp_path, "val", val_list=listing).files] == ["000002_10", "000003_10"]
    assert len(Kitti2015Dataset(tmp_path, "train", val_list=listing)) == 4
    listing.write_text("000042\n")
    with pytest.raises(DataError, match="000042") as error:
        Kitti2015Dataset(tmp_path, "val", val_list=listing)
    assert_one_line_naming(error, listing)


def test_kitti_layout_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError) as error:
        Kitti2015Dataset(tmp_path / "kitti")
    assert_one_line_naming(error, tmp_path / "kitti")
    make_kitti(tmp_path, 2015)
    with pytest.raises(DataError, match="no such folder") as error:
        Kitti2012Dataset(tmp_path)  # a KITTI 2015 folder is not a KITTI 2012 one
    assert_one_line_naming(error, tmp_path / "training" / "colored_0")
    right = tmp_path / "training" / "image_3" / "000003_10.png"
    right.unlink()
    with pytest.raises(DataError, match="missing right view") as error:
        Kitti2015Dataset(tmp_path, "all")
    assert_one_line_naming(error, right)


def test_kitti_corrupt_files_while_iterating(tmp_path: Path) -> None:
    make_kitti(tmp_path, 2015, frames=3)
    training = tmp_path / "training"
    (training / "image_2" / "000001_10.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    cv2.imwrite(str(training / "disp_occ_0" / "000002_10.png"), np.full((H, W), 7, np.uint8))  # 8-bit
    data = Kitti2015Dataset(tmp_path, "all")
    with pytest.raises(CorruptSampleError, match="cannot read image") as error:
        data[1]
    assert_one_line_naming(error, training / "image_2" / "000001_10.png")
    with pytest.raises(CorruptSampleError, match="16-bit"):
        data[2]
    # What a training loop does: count and skip.
    good, skipped = 0, 0
    for index in range(len(data)):
        try:
            data[index]
            good += 1
        except CorruptSampleError:
            skipped += 1
    assert (good, skipped) == (1, 2)


def test_left_right_size_mismatch_names_both_files(tmp_path: Path) -> None:
    make_kitti(tmp_path, 2015, frames=1)
    right = tmp_path / "training" / "image_3" / "000000_10.png"
    write_rgb(right, 7, size=(H, W + 2))
    with pytest.raises(DataError, match="size mismatch") as error:
        Kitti2015Dataset(tmp_path, "all")[0]
    assert_one_line_naming(error, right)
    assert str(tmp_path / "training" / "image_2" / "000000_10.png") in str(error.value)


# ---------------------------------------------------------------- Middlebury and ETH3D


def write_pfm_scene(folder: Path, gt_folder: Path, seed: int, gt_name: str, mask: bool) -> np.ndarray:
    write_rgb(folder / "im0.png", seed, grey=gt_folder != folder)
    write_rgb(folder / "im1.png", seed + 1, grey=gt_folder != folder)
    (folder / "calib.txt").write_text(CALIB)
    disparity = disparity_map(seed)
    disparity[0, 0] = np.inf  # no ground truth
    write_pfm(gt_folder / gt_name, disparity)
    if mask:
        values = np.full((H, W), 255, np.uint8)
        values[:, 1] = 128  # occluded
        values[:, 2] = 0  # unknown
        cv2.imwrite(str(gt_folder / "mask0nocc.png"), values)
    return disparity


def test_middeval3_reads_masks_and_infinite_disparity(tmp_path: Path) -> None:
    scenes = ["Adirondack", "ArtL", "Jadeplant", "Motorcycle", "Piano", "Pipes"]
    for i, scene in enumerate(scenes):
        folder = tmp_path / "trainingH" / scene
        write_pfm_scene(folder, folder, i, "disp0GT.pfm", mask=True)
    data = MiddleburyDataset(tmp_path, "all")
    assert [f.name for f in data.files] == [f"middlebury/H/{s}" for s in scenes]
    assert [f.name for f in MiddleburyDataset(tmp_path, "val").files] == ["middlebury/H/Adirondack", "middlebury/H/Pipes"]
    sample = data[1]
    assert not sample.valid[0, 0] and sample.disparity[0, 0] == 0.0 and sample.valid.sum() == H * W - 1
    expected = disparity_map(1)
    np.testing.assert_array_equal(sample.disparity[sample.valid], expected[sample.valid])
    assert not sample.nonocc[:, 1:3].any() and not sample.nonocc[0, 0]
    assert sample.nonocc[1:, 3:].all()
    calib = data.calibration(0)
    assert (calib.width, calib.height, calib.ndisp, calib.baseline_mm) == (1920, 1080, 170, 536.62)
    assert calib.cam0[0][0] == 1733.74 and calib.vmax == 142.0
    with pytest.raises(DataError, match="no such folder") as error:
        MiddleburyDataset(tmp_path, "all", resolution="F")
    assert_one_line_naming(error, tmp_path / "trainingF")
    # Pointing at a trainingX folder picks that resolution.
    assert MiddleburyDataset(tmp_path / "trainingH", "all").files[0].name == "middlebury/H/Adirondack"


def test_middeval3_missing_ground_truth(tmp_path: Path) -> None:
    folder = tmp_path / "trainingQ" / "Teddy"
    write_pfm_scene(folder, folder, 0, "disp0GT.pfm", mask=True)
    (folder / "disp0GT.pfm").unlink()
    with pytest.raises(DataError, match="missing ground truth") as error:
        MiddleburyDataset(tmp_path, "all", resolution="Q")
    assert_one_line_naming(error, folder / "disp0GT.pfm")


def test_middlebury2014_perfect_scenes(tmp_path: Path) -> None:
    for i, scene in enumerate(["Backpack-perfect", "Cable-perfect"]):
        write_pfm_scene(tmp_path / scene, tmp_path / scene, i, "disp0.pfm", mask=False)
    write_rgb(tmp_path / "Cable-imperfect" / "im0.png", 9)  # not a -perfect scene: ignored
    data = Middlebury2014Dataset(tmp_path, "all")
    assert [f.name for f in data.files] == ["middlebury2014/Backpack", "middlebury2014/Cable"]
    sample = data[0]
    assert sample.nonocc is None and not sample.valid[0, 0]
    assert data.calibration(1).ndisp == 170
    with pytest.raises(DataError, match="no Middlebury 2014 scenes") as error:
        Middlebury2014Dataset(tmp_path / "Cable-imperfect")
    assert_one_line_naming(error, tmp_path / "Cable-imperfect")


def test_eth3d_images_and_ground_truth_side_by_side(tmp_path: Path) -> None:
    for i, scene in enumerate(["delivery_area_1l", "electro_1l"]):
        gt = tmp_path / "two_view_training_gt" / scene
        gt.mkdir(parents=True)
        write_pfm_scene(tmp_path / "two_view_training" / scene, gt, i, "disp0GT.pfm", mask=True)
    data = ETH3DDataset(tmp_path)
    assert [f.name for f in data.files] == ["eth3d/delivery_area_1l", "eth3d/electro_1l"]
    sample = data[1]
    # Greyscale images come out as three equal RGB channels.
    assert sample.left.shape == (H, W, 3) and (sample.left[:, :, 0] == sample.left[:, :, 2]).all()
    assert not sample.nonocc[:, 1].any() and sample.nonocc[2:, 4:].all()
    mask = tmp_path / "two_view_training_gt" / "electro_1l" / "mask0nocc.png"
    mask.write_bytes(b"garbage")
    with pytest.raises(CorruptSampleError) as error:
        data[1]
    assert_one_line_naming(error, mask)


def test_eth3d_missing_ground_truth_folder(tmp_path: Path) -> None:
    write_rgb(tmp_path / "two_view_training" / "playground_1l" / "im0.png", 0)
    with pytest.raises(DataError, match="no such folder") as error:
        ETH3DDataset(tmp_path)
    assert_one_line_naming(error, tmp_path / "two_view_training_gt")


def test_calibration_errors(tmp_path: Path) -> None:
    path = tmp_path / "calib.txt"
    path.write_text(CALIB.replace("baseline=536.62\n", ""))
    with pytest.raises(DataError, match="baseline") as error:
        read_calibration(path)
    assert_one_line_naming(error, path)
    path.write_text(CALIB.replace("0 0 1]", "0 1]", 1))
    with pytest.raises(DataError, match="cam0"):
        read_calibration(path)
    path.write_text(CALIB + "extra_key=12\n")
    calib = read_calibration(path)
    assert calib.extra == {"extra_key": "12"}
    depth = calib.depth_mm(np.array([170.0]))
    assert depth[0] == pytest.approx(536.62 * 1733.74 / 170.0)


# ---------------------------------------------------------------- registry


def test_parse_data_spec() -> None:
    sources = parse_data_spec("kitti2015:/data/k15, KITTI2012:/data/k12,synthetic,synthetic:16,middlebury:C:/mb")
    assert [(s.name, s.path, s.count) for s in sources] == [
        ("kitti2015", Path("/data/k15"), None),
        ("kitti2012", Path("/data/k12"), None),
        ("synthetic", None, None),
        ("synthetic", None, 16),
        ("middlebury", Path("C:/mb"), None),
    ]


@pytest.mark.parametrize(
    "text, words",
    [
        ("kiti2015:/x", "did you mean 'kitti2015'"),
        ("sceneflow", "needs a folder"),
        ("synthetic:lots", "sample count"),
        ("synthetic:0", "sample count"),
        ("kitti2015:/x,", "empty"),
        ("", "empty"),
    ],
)
def test_parse_data_spec_errors(text: str, words: str) -> None:
    with pytest.raises(DataError, match=words) as error:
        parse_data_spec(text)
    assert "\n" not in str(error.value)


def test_build_dataset_concatenates_a_joint_mix(tmp_path: Path) -> None:
    make_kitti(tmp_path / "k15", 2015)
    make_kitti(tmp_path / "k12", 2012)
    mix = build_dataset(f"kitti2015:{tmp_path / 'k15'},kitti2012:{tmp_path / 'k12'},synthetic:3", "train",
                        synthetic=SyntheticConfig(H * 2, W * 2))
    assert len(mix) == 4 + 4 + 3
    assert mix[4].name == "000001_10" and mix[8].name.startswith("synthetic/train/")
    make_sceneflow(tmp_path / "sf", "finalpass")
    assert len(build_dataset(f"sceneflow-finalpass:{tmp_path / 'sf'}", "val")) == 1
    single = build_dataset(f"kitti2015:{tmp_path / 'k15'}", "val")
    assert isinstance(single, Kitti2015Dataset) and len(single) == 2
    with pytest.raises(DataError) as error:
        build_dataset(f"eth3d:{tmp_path / 'nowhere'}", "all")
    assert_one_line_naming(error, tmp_path / "nowhere")


# ---------------------------------------------------------------- transforms


def coordinate_sample(h: int, w: int, nonocc: bool = True) -> StereoSample:
    """A sample whose values encode pixel coordinates, to check that arrays stay aligned."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    left = np.stack([xs, ys, np.full_like(xs, 100.0)], axis=-1)
    return StereoSample(
        left=left, right=left + 1.0, disparity=xs / 4.0, valid=(xs + ys) % 3 != 0,
        nonocc=(xs % 2 == 0) if nonocc else None, name="coords",
    )


def unnormalise(t: torch.Tensor) -> np.ndarray:
    mean, std = torch.tensor(IMAGENET_MEAN)[:, None, None], torch.tensor(IMAGENET_STD)[:, None, None]
    return ((t * std + mean) * 255.0).permute(1, 2, 0).numpy()


def test_to_tensors_normalises_with_imagenet_statistics() -> None:
    grey = np.tile(np.array(IMAGENET_MEAN, np.float32) * 255.0, (2, 3, 1))
    sample = StereoSample(grey, grey + 255 * np.array(IMAGENET_STD, np.float32), np.ones((2, 3), np.float32),
                          np.ones((2, 3), bool), None, "g")
    out = to_tensors(sample)
    torch.testing.assert_close(out["left"], torch.zeros(3, 2, 3))
    torch.testing.assert_close(out["right"], torch.ones(3, 2, 3))
    assert out["disparity"].shape == (1, 2, 3) and out["disparity"].dtype == torch.float32
    assert out["valid"].dtype == torch.bool and torch.equal(out["nonocc"], out["valid"])


def test_train_transform_crops_all_arrays_at_the_same_place() -> None:
    torch.manual_seed(0)
    transform = TrainTransform((16, 24), jitter=None)
    sample = coordinate_sample(40, 60)
    tops, lefts = set(), set()
    for _ in range(5):
        out = transform(sample)
        assert out["left"].shape == (3, 16, 24) and out["disparity"].shape == (1, 16, 24)
        left = unnormalise(out["left"])
        x0, y0 = int(round(left[0, 0, 0])), int(round(left[0, 0, 1]))
        tops.add(y0), lefts.add(x0)
        np.testing.assert_allclose(unnormalise(out["right"]), left + 1.0, atol=1e-3)
        np.testing.assert_allclose(out["disparity"][0].numpy(), sample.disparity[y0:y0 + 16, x0:x0 + 24])
        assert torch.equal(out["valid"][0], torch.from_numpy(sample.valid[y0:y0 + 16, x0:x0 + 24]))
        assert torch.equal(out["nonocc"][0], torch.from_numpy((sample.nonocc & sample.valid)[y0:y0 + 16, x0:x0 + 24]))
    assert len(tops) > 1 and len(lefts) > 1


def test_train_transform_pads_small_images() -> None:
    out = TrainTransform((16, 16), jitter=None)(coordinate_sample(10, 12))
    assert out["left"].shape == (3, 16, 16)
    assert not out["valid"][0, 10:].any() and not out["valid"][0, :, 12:].any()


def test_color_jitter_same_or_independent_per_view() -> None:
    image = np.random.default_rng(0).uniform(20, 230, size=(8, 8, 3)).astype(np.float32)
    generator = torch.Generator().manual_seed(1)
    left, right = ColorJitter()(image, image.copy(), generator)
    np.testing.assert_array_equal(left, right)
    assert np.abs(left - image).mean() > 0.5 and 0 <= left.min() and left.max() <= 255
    left, right = ColorJitter(independent=True)(image, image.copy(), generator)
    assert np.abs(left - right).mean() > 0.5
    neutral = ColorJitter(brightness=0, contrast=0, saturation=0, hue=0, gamma=(1, 1))
    np.testing.assert_allclose(neutral(image, image, generator)[0], image, atol=1e-3)


def test_eval_transform_pads_to_64_without_moving_pixels() -> None:
    sample = coordinate_sample(70, 100)
    out = EvalTransform()(sample)
    assert out["left"].shape == (3, 128, 128)
    np.testing.assert_allclose(out["disparity"][0, :70, :100].numpy(), sample.disparity)
    assert not out["valid"][0, 70:].any() and not out["valid"][0, :, 100:].any()
    np.testing.assert_allclose(unnormalise(out["left"])[69, 127], sample.left[69, 99], atol=1e-3)  # edge replicated


def test_eval_transform_resize_scales_disparity_by_width_factor() -> None:
    sample = coordinate_sample(60, 100, nonocc=False)
    sample.valid[:] = True
    out = EvalTransform(mode="resize")(sample)
    assert out["left"].shape == (3, 64, 128)
    # Nearest-neighbour ground truth, times 128 / 100.
    assert out["disparity"].max().item() == pytest.approx(99 / 4 * 1.28, rel=1e-5)
    assert torch.equal(out["nonocc"], out["valid"])


def test_transformed_samples_collate(tmp_path: Path) -> None:
    make_kitti(tmp_path, 2015)
    data = Kitti2015Dataset(tmp_path, "train", transform=TrainTransform((4, 8)))
    batch = next(iter(DataLoader(data, batch_size=2)))
    assert batch["left"].shape == (2, 3, 4, 8) and batch["valid"].dtype == torch.bool
    assert batch["name"] == ["000001_10", "000002_10"]
