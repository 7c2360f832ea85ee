"""Files behind image names that are not 8- or 16-bit images (5-channel, int32 or float TIFF data, garbage, empty)
give one line naming the file in every reader, in evaluate and in predict; OpenCV's own log stays silent."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import fadnet_nas
from fadnet_nas import cli, evaluate, predict
from fadnet_nas.data import CorruptSampleError, Kitti2015Dataset, MiddleburyDataset, SceneFlowDataset
from fadnet_nas.data.decode import read_gray_u8, read_rgb

from .test_readers import make_kitti, make_sceneflow, write_pfm_scene


def write_tiff(path: Path, array: np.ndarray) -> None:
    """A baseline little-endian TIFF of one strip, any channel count (OpenCV writes at most 4 channels)."""
    a = np.ascontiguousarray(array)
    h, w = a.shape[:2]
    channels = 1 if a.ndim == 2 else a.shape[2]
    bits, sample_format = a.dtype.itemsize * 8, {"u": 1, "i": 2, "f": 3}[a.dtype.kind]
    data = a.astype(a.dtype.newbyteorder("<")).tobytes()
    per_channel = struct.pack(f"<{channels}H", *[bits] * channels) + struct.pack(f"<{channels}H", *[sample_format] * channels)
    tags = 11
    extra_at = 8 + 2 + 12 * tags + 4
    data_at = extra_at + len(per_channel)
    short = lambda tag, value: struct.pack("<HHIHH", tag, 3, 1, value, 0)  # noqa: E731
    long = lambda tag, value: struct.pack("<HHII", tag, 4, 1, value)  # noqa: E731
    many = lambda tag, offset: struct.pack("<HHII", tag, 3, channels, offset)  # noqa: E731
    ifd = b"".join([
        long(256, w), long(257, h),
        many(258, extra_at) if channels > 2 else short(258, bits),
        short(259, 1), short(262, 2 if channels >= 3 else 1), long(273, data_at), short(277, channels), long(278, h),
        long(279, len(data)), short(284, 1),
        many(339, extra_at + 2 * channels) if channels > 2 else short(339, sample_format),
    ])
    if channels <= 2:
        per_channel = b"\0" * len(per_channel)  # (not referenced: keeps the offsets the same)
    path.write_bytes(b"II*\0" + struct.pack("<I", 8) + struct.pack("<H", tags) + ifd + struct.pack("<I", 0)
                     + per_channel + data)


def _opencv_tiff(path: Path, array: np.ndarray) -> None:
    """What the issue did: cv2.imwrite of the array to a .tiff, then renamed to the image's name."""
    tiff = path.with_suffix(".tiff")
    assert cv2.imwrite(str(tiff), array)
    os.replace(tiff, path)


H, W = 8, 12
BAD = {
    "five-channel TIFF": lambda p: write_tiff(p, np.full((H, W, 5), 100, np.uint8)),
    "int32 TIFF": lambda p: _opencv_tiff(p, np.full((H, W), 1000, np.int32)),
    "int32 colour TIFF": lambda p: _opencv_tiff(p, np.full((H, W, 3), 1000, np.int32)),
    "float TIFF": lambda p: _opencv_tiff(p, np.full((H, W, 3), 0.5, np.float32)),
    "garbage": lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\nnot really"),
    "empty": lambda p: p.write_bytes(b""),
}


def _one_line_naming(error: pytest.ExceptionInfo, path: Path) -> str:
    message = str(error.value)
    assert str(path) in message and "\n" not in message, message
    return message


def test_the_tiff_writer_writes_what_opencv_reads_back(tmp_path):
    rgb = np.arange(H * W * 3, dtype=np.uint8).reshape(H, W, 3)
    write_tiff(tmp_path / "ok.png", rgb)
    np.testing.assert_array_equal(read_rgb(tmp_path / "ok.png"), rgb.astype(np.float32))  # a TIFF stores RGB


@pytest.mark.parametrize("kind", sorted(BAD))
def test_every_image_reader_names_the_file_in_one_line(tmp_path, kind, capfd):
    path = tmp_path / "im.png"
    BAD[kind](path)
    for read in (read_rgb, read_gray_u8):
        with pytest.raises(CorruptSampleError) as error:
            read(path)
        message = _one_line_naming(error, path)
        assert error.value.path == str(path)
        if "TIFF" in kind:
            assert "TIFF data" in message
    assert capfd.readouterr().err == ""  # OpenCV's multi-line log is silenced


@pytest.mark.parametrize("kind", ["five-channel TIFF", "int32 TIFF", "float TIFF"])
def test_the_data_set_readers_name_the_file(tmp_path, kind):
    make_kitti(tmp_path / "kitti", 2015, frames=2)
    kitti_left = tmp_path / "kitti" / "training" / "image_2" / "000001_10.png"
    BAD[kind](kitti_left)
    make_sceneflow(tmp_path / "sceneflow")
    sceneflow = SceneFlowDataset(tmp_path / "sceneflow", "train")
    sceneflow_right = sceneflow.files[0].right
    BAD[kind](sceneflow_right)
    scene = tmp_path / "middlebury" / "trainingH" / "Adirondack"
    write_pfm_scene(scene, scene, 0, "disp0GT.pfm", mask=True)
    BAD[kind](scene / "mask0nocc.png")
    for data, index, path in ((Kitti2015Dataset(tmp_path / "kitti", "all"), 1, kitti_left), (sceneflow, 0, sceneflow_right),
                              (MiddleburyDataset(tmp_path / "middlebury", "all"), 0, scene / "mask0nocc.png")):
        with pytest.raises(CorruptSampleError) as error:
            data[index]
        _one_line_naming(error, path)


@pytest.fixture
def tiny(tmp_path):
    spec = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
    fadnet_nas.dump_spec(spec, tmp_path / "tiny.yaml")
    torch.manual_seed(0)
    fadnet_nas.save_checkpoint(tmp_path / "w.pth", fadnet_nas.build_model(spec))
    return ["--spec", str(tmp_path / "tiny.yaml"), "--weights", str(tmp_path / "w.pth"), "--device", "cpu"]


@pytest.mark.parametrize("kind", ["five-channel TIFF", "int32 colour TIFF"])
def test_evaluate_and_predict_give_one_line_exit_2(tmp_path, tiny, kind, capfd):
    make_kitti(tmp_path / "kitti", 2015, frames=1)
    left = tmp_path / "kitti" / "training" / "image_2" / "000000_10.png"
    BAD[kind](left)
    assert cli.run(evaluate.main, [*tiny, "--data", f"kitti2015:{tmp_path / 'kitti'}", "--split", "all",
                                   "--no-progress"]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {left}: holds TIFF data") or \
        err.startswith(f"error: {left}: cannot read image (TIFF data"), err
    right = tmp_path / "kitti" / "training" / "image_3" / "000000_10.png"
    assert cli.run(predict.main, [*tiny, str(left), str(right), "-o", str(tmp_path / "d.png")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and str(left) in err and "Traceback" not in err, err
    assert not (tmp_path / "d.png").exists()
