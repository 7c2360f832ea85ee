"""PFM reading and writing: both byte orders, both channel counts, row order, bad files."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from fadnet_nas.data import read_pfm, write_pfm
from fadnet_nas.errors import DataError


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("shape", [(5, 7), (4, 6, 3)])
def test_round_trip_in_both_byte_orders(tmp_path: Path, little_endian: bool, shape: tuple[int, ...]) -> None:
    array = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    array.flat[3] = np.inf  # Middlebury marks missing ground truth this way
    path = tmp_path / "d.pfm"
    write_pfm(path, array, little_endian=little_endian)
    header = path.read_bytes().split(b"\n")[:3]
    assert header[0] == (b"PF" if len(shape) == 3 else b"Pf")
    assert header[1] == f"{shape[1]} {shape[0]}".encode()
    assert float(header[2]) < 0 if little_endian else float(header[2]) > 0
    back = read_pfm(path)
    assert back.dtype == np.float32 and back.shape == shape
    np.testing.assert_array_equal(back, array)


def test_hand_written_big_endian_file_is_flipped_to_top_down(tmp_path: Path) -> None:
    # Rows are stored bottom-up: the first stored row (1, 2, 3) is the image's LAST row.
    stored = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    path = tmp_path / "big.pfm"
    path.write_bytes(b"Pf\n3 2\n1.0\n" + struct.pack(">6f", *stored))
    np.testing.assert_array_equal(read_pfm(path), np.array([[4, 5, 6], [1, 2, 3]], np.float32))


def test_hand_written_little_endian_colour_file(tmp_path: Path) -> None:
    path = tmp_path / "rgb.pfm"
    path.write_bytes(b"PF\n1 1\n-1.000000\n" + struct.pack("<3f", 0.5, 1.5, 2.5))
    np.testing.assert_array_equal(read_pfm(path), np.array([[[0.5, 1.5, 2.5]]], np.float32))


def test_first_sample_that_looks_like_whitespace_is_kept(tmp_path: Path) -> None:
    # Big-endian 1.5046328e-36 starts with byte 0x09 (tab): the header ends after ONE byte.
    value = struct.unpack(">f", b"\x09\x00\x00\x00")[0]
    path = tmp_path / "tab.pfm"
    path.write_bytes(b"Pf\n1 1\n1\n" + struct.pack(">f", value))
    assert read_pfm(path)[0, 0] == np.float32(value)


@pytest.mark.parametrize(
    "content, words",
    [
        (b"P6\n1 1\n255\n\x00\x00\x00", "not a PFM"),
        (b"Pf\n2 x\n-1\n" + bytes(8), "malformed"),
        (b"Pf\n2 2\n0\n" + bytes(16), "malformed"),
        (b"Pf\n4 4\n-1\n" + bytes(20), "truncated"),
        (b"Pf\n4 4", "truncated"),
        (b"", "truncated"),
    ],
)
def test_corrupt_files_raise_data_error_naming_the_path(tmp_path: Path, content: bytes, words: str) -> None:
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(DataError, match=words) as caught:
        read_pfm(path)
    message = str(caught.value)
    assert str(path) in message and "\n" not in message


def test_missing_file_is_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="cannot read PFM"):
        read_pfm(tmp_path / "nope.pfm")


def test_write_is_atomic_and_rejects_bad_shapes(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "x.pfm"
    write_pfm(path, np.ones((2, 2, 1)), scale=2.0)
    assert read_pfm(path).shape == (2, 2)
    assert [p.name for p in path.parent.iterdir()] == ["x.pfm"]  # no temporary left behind
    with pytest.raises(ValueError):
        write_pfm(path, np.ones((2, 2, 2)))
    with pytest.raises(ValueError):
        write_pfm(path, np.ones((2, 2)), scale=-1.0)
