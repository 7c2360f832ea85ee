"""Atomic writes (checkpoints, specs, exports): temp file + rename, with the usual file mode."""

from __future__ import annotations

import os
from pathlib import Path

from fadnet_nas.files.atomic import atomic_write_text


def test_atomic_writes_get_the_usual_file_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "new.yaml", "a: 1\n")
        assert (tmp_path / "new.yaml").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
        (tmp_path / "kept.yaml").write_text("a: 0\n")
        (tmp_path / "kept.yaml").chmod(0o640)
        atomic_write_text(tmp_path / "kept.yaml", "a: 2\n")
        assert (tmp_path / "kept.yaml").stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)
