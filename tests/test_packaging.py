"""A regular (non-editable) install works from outside the checkout: a wheel, a fresh environment."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from .helpers import ROOT


def _run(*args: str | Path, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(wheel, the fresh environment's python, a folder outside the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    # build from a copy of the sources: an in-tree build/ folder could carry files deleted since
    source = tmp / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "studies",
                                                                "runs", "__pycache__", ".pytest_cache"))
    build = _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", tmp / "dist",
                 source, cwd=tmp)
    assert build.returncode == 0, build.stderr
    wheel = next((tmp / "dist").glob("fadnet_nas-*.whl"))
    venv = tmp / "venv"
    made = _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp)
    assert made.returncode == 0, made.stderr
    python = venv / "bin" / "python"
    site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp).stdout.strip())
    # The dependencies (torch, optuna, ...) come from this test's environment: a .pth line puts its
    # site-packages on the path without making it a site dir, so its editable fadnet_nas is not seen.
    (site / "test-dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    install = _run(sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", "--no-index", wheel,
                   cwd=tmp)
    assert install.returncode == 0, install.stderr
    outside = tmp / "elsewhere"
    outside.mkdir()
    return wheel, python, outside


def test_the_wheel_carries_specs_spaces_and_profiles(installed):
    names = set(zipfile.ZipFile(installed[0]).namelist())
    for variant in ("fadnet-t", "fadnet-s", "fadnet-m", "fadnet++"):
        assert f"fadnet_nas/spaces/{variant}.yaml" in names and f"fadnet_nas/spaces/{variant}-ncc.yaml" in names
    assert "fadnet_nas/spaces/ratio-pairs.yaml" in names and "fadnet_nas/spaces/ratio-pairs-ncc.yaml" in names
    for device in ("rtx2070", "p40", "t4", "v100", "tx2", "agx"):
        assert f"fadnet_nas/cost/device_profiles/{device}.yaml" in names


def test_variants_spaces_and_profiles_are_found_from_another_folder(installed):
    _, python, outside = installed
    code = ("import fadnet_nas, fadnet_nas.cost as c, json; "
            "print(json.dumps([fadnet_nas.__file__, fadnet_nas.variant('fadnet-s').encoder_ratio, "
            "fadnet_nas.list_variants(), fadnet_nas.list_spaces(), c.list_profiles()]))")
    result = _run(python, "-c", code, cwd=outside)
    assert result.returncode == 0, result.stderr
    where, ratio, variants, spaces, profiles = json.loads(result.stdout)
    assert str(python.parent.parent) in where and str(ROOT) not in where  # the installed copy, not the checkout
    assert ratio == 4 and {"fadnet-t", "fadnet-s", "fadnet-m", "fadnet++"} <= set(variants)
    assert spaces == ["ratio-pairs-ncc", "ratio-pairs"] and "agx" in profiles


def test_info_predicts_on_a_builtin_profile_through_the_console_script(installed):
    _, python, outside = installed
    result = _run(python.parent / "fadnet-info", "--spec", "fadnet-s", "--device", "agx", "--latency", "--json",
                  cwd=outside)
    assert result.returncode == 0, result.stderr
    latency = json.loads(result.stdout)["latency"]
    assert latency["source"] == "predicted" and latency["profile"] == "agx"
    assert str(ROOT) not in latency["profile_file"]


def test_a_quick_search_runs_and_exports(installed):
    _, python, outside = installed
    result = _run(python, "-m", "fadnet_nas.search", "--quick", "--budget-ms", "66", "--device", "agx",
                  "--storage", "sqlite:///studies/quick.db", "-o", "studies", "--no-progress", cwd=outside)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (outside / "studies" / "best.yaml").is_file() and (outside / "studies" / "quick.db").is_file()
