"""Names and paths the toolkit writes: safe file names, paths kept inside their output folder,
and output locations checked for writability before long work starts."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from ..errors import OutputError, UsageError
from .atomic import write_target

_UNSAFE = re.compile(r"[^A-Za-z0-9+.-]+")


def safe_name(text: str, what: str = "name") -> str:
    """``text`` as a file name of its own: no folder separators, no leading dots, nothing outside
    ``A-Za-z0-9+.-`` (runs of anything else become one ``-``).

    >>> safe_name("agx 66ms")
    'agx-66ms'
    >>> safe_name("../../x")
    'x'
    """
    name = _UNSAFE.sub("-", str(text)).strip("-.")
    name = re.sub(r"\.{2,}", ".", name)
    if not name:
        raise UsageError(f"{text!r} has no characters usable in a file name (A-Z a-z 0-9 + . -)", field=what)
    return name


def inside(folder: str | os.PathLike[str], name: str) -> Path:
    """``folder / name``, refusing any ``name`` that would land outside ``folder``."""
    base = Path(folder).resolve()
    path = (base / name).resolve()
    if path.parent != base:
        raise UsageError(f"{name!r}: would be written outside {folder}")
    return Path(folder) / name


def _probe(folder: Path, what: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OutputError(f"{what} {folder}: cannot write there ({exc.strerror or exc})", field=what) from None


def output_folder(path: str | os.PathLike[str], what: str = "output") -> Path:
    """``path`` as a writable folder, created if missing: checked before long work, not after it.

    Errors name ``what`` (their :attr:`~fadnet_nas.errors.FadnetError.field`) and the path."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{what} {folder}: exists and is not a folder", field=what)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{what} {folder}: cannot create the folder ({exc.strerror or exc})", field=what) from None
    _probe(folder, what)
    return folder


def output_file(path: str | os.PathLike[str], what: str = "output") -> Path:
    """``path`` as a file that can be written: not a folder, in a folder that exists or can be made, and
    nothing a write must not replace (a FIFO, a device, a socket: see :func:`~.atomic.write_target`)."""
    file = Path(path)
    if file.is_dir():
        raise UsageError(f"{what} {file}: is a folder; give a file name", field=what)
    try:
        target = write_target(file)
    except OutputError as exc:  # (OutputPathError too: the same class again, with the setting named)
        raise type(exc)(f"{what} {exc}", field=what) from None
    output_folder(target.parent if str(target.parent) else ".", what)
    return file
