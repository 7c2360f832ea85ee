"""The kernel cache is trusted only when it is ours: folder 0700, every library checked against the SHA-256
recorded at its build, a planted or broken file rebuilt (never loaded), builds locked across processes.

Everything happens in the test's own ``tmp_path`` (``FADNET_NAS_CACHE`` points there)."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest

from fadnet_nas.deploy.kernel_cache import cached_library, check_library, record_path, sha256_of, trusted_folder

from ..helpers import ROOT

needs_gxx = pytest.mark.skipif(shutil.which("g++") is None, reason="needs g++")


class FakeCompiler:
    """Stands in for g++ in the cache's own tests: writes a known payload and counts its builds."""

    def __init__(self) -> None:
        self.builds = 0

    def __call__(self, out: Path) -> None:
        self.builds += 1
        out.write_bytes(b"\x7fELF good library " * 100)


@pytest.fixture
def folder(tmp_path):
    return trusted_folder(tmp_path / "cache" / "kernels")


def test_the_folder_is_created_private_and_a_build_is_recorded(folder):
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    compiler = FakeCompiler()
    library = cached_library(folder, "k-1.so", compiler)
    assert library == folder / "k-1.so" and compiler.builds == 1
    assert record_path(library).read_text().split() == [sha256_of(library), "k-1.so"]
    assert check_library(library) is None
    assert cached_library(folder, "k-1.so", compiler) == library and compiler.builds == 1  # reused, not rebuilt
    assert sorted(p.name for p in folder.iterdir()) == ["k-1.so", "k-1.so.lock", "k-1.so.sha256"]  # no temporary file


@pytest.mark.parametrize("damage", ["truncated", "garbage", "no-record", "wrong-record", "symlink", "group-writable"])
def test_a_library_that_fails_the_check_is_rebuilt(folder, tmp_path, damage):
    compiler = FakeCompiler()
    library = cached_library(folder, "k-1.so", compiler)
    good = library.read_bytes()
    if damage == "truncated":
        library.write_bytes(good[:10])
    elif damage == "garbage":
        library.write_bytes(b"not a library")
    elif damage == "no-record":
        library.write_bytes(b"planted")
        record_path(library).unlink()
    elif damage == "wrong-record":
        record_path(library).write_text("0" * 64 + "  k-1.so\n")
    elif damage == "symlink":
        (tmp_path / "elsewhere.so").write_bytes(good)
        library.unlink()
        library.symlink_to(tmp_path / "elsewhere.so")
    elif damage == "group-writable":
        library.chmod(0o775)
    assert check_library(library) is not None
    assert cached_library(folder, "k-1.so", compiler) == library and compiler.builds == 2
    assert library.read_bytes() == good and not library.is_symlink() and check_library(library) is None


def _refuses(tmp_path, make_untrusted) -> None:
    cache = tmp_path / "shared"
    cache.mkdir()
    make_untrusted(cache)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = trusted_folder(cache)
        second = trusted_folder(cache)
    assert len(caught) == 1 and f"kernel cache {cache}:" in str(caught[0].message) and "not trusted" in str(caught[0].message)
    assert first == second and first != cache and stat.S_IMODE(first.stat().st_mode) == 0o700
    assert first.stat().st_uid == os.getuid()
    cached_library(first, "k-1.so", FakeCompiler())
    assert list(cache.iterdir()) == []  # nothing built into, or read from, the untrusted folder


@pytest.mark.parametrize("mode", [0o770, 0o707, 0o777])
def test_a_folder_writable_by_others_is_not_used(tmp_path, mode):
    _refuses(tmp_path, lambda folder: folder.chmod(mode))


@pytest.mark.skipif(os.getuid() != 0, reason="giving a folder to another user needs root")
def test_a_folder_owned_by_another_user_is_not_used(tmp_path):
    _refuses(tmp_path, lambda folder: os.chown(folder, 4242, 4242))


# ---- the real library, in processes of their own ------------------------------------------------------------


def _python(code: str, cache: Path, **env: str) -> subprocess.Popen:
    environment = dict(os.environ, PYTHONPATH=str(ROOT), FADNET_NAS_CACHE=str(cache), **env)
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=environment,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


LOAD = """
    import warnings
    warnings.simplefilter("error")  # any warning (a fallback, an untrusted folder) fails the process
    from fadnet_nas.deploy import kernel_library
    assert kernel_library.kernel_available()
    print(kernel_library.build())
"""

PLANTED = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE* f = fopen(MARKER, "w");
    if (f) { fputs("the planted library ran\n", f); fclose(f); }
}
"""


def _plant(path: Path, marker: Path, work: Path) -> None:
    source = work / "planted.c"
    source.write_text(PLANTED)
    subprocess.run(["g++", "-shared", "-fPIC", "-x", "c++", str(source), f'-DMARKER="{marker}"', "-o", str(path)],
                   check=True, capture_output=True)


@needs_gxx
@pytest.mark.parametrize("how", ["without-record", "with-a-record-in-an-untrusted-folder"])
def test_a_planted_library_is_never_loaded(tmp_path, monkeypatch, how):
    from fadnet_nas.deploy import kernel_library

    cache = tmp_path / "cache"
    monkeypatch.setenv("FADNET_NAS_CACHE", str(cache))
    target = kernel_library.library_path()  # the name the loader computes
    target.parent.mkdir(parents=True, mode=0o700)
    marker = tmp_path / "MARKER"
    _plant(target, marker, tmp_path)
    code = LOAD
    if how == "with-a-record-in-an-untrusted-folder":
        record_path(target).write_text(f"{sha256_of(target)}  {target.name}\n")  # a record that matches the plant
        target.parent.chmod(0o777)
        code = LOAD.replace('warnings.simplefilter("error")', 'warnings.filterwarnings("error", message="thin convolution")')
    process = _python(code, cache)
    out, err = process.communicate(timeout=900)
    assert not marker.exists(), "the planted library's constructor ran"
    assert process.returncode == 0, err[-3000:]
    built = Path(out.strip().splitlines()[-1])
    if how == "without-record":
        assert built == target and check_library(target) is None  # rebuilt in place, and recorded
    else:  # built into a private folder instead, with one warning
        assert built.parent != target.parent and built.name == target.name and "is not trusted" in err


@needs_gxx
def test_two_processes_building_into_one_empty_cache_both_succeed(tmp_path):
    cache = tmp_path / "cache"
    processes = [_python(LOAD, cache) for _ in range(2)]
    results = [p.communicate(timeout=900) for p in processes]
    for process, (_out, err) in zip(processes, results):
        assert process.returncode == 0, err[-3000:]
    paths = {Path(out.strip().splitlines()[-1]) for out, _ in results}
    assert len(paths) == 1
    library = paths.pop()
    assert check_library(library) is None
    assert sorted(p.name for p in library.parent.iterdir()) == sorted(
        [library.name, library.name + ".lock", library.name + ".sha256"])
    assert stat.S_IMODE(library.parent.stat().st_mode) == 0o700

