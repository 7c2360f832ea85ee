"""Atomic file writes: a temporary file in the target folder, then ``os.replace``.

Checkpoints, specs and exports go through here so that an interrupted run never leaves a
half-written file where a complete one is expected. A write that fails (a full disk, a folder
that is not writable) removes its temporary file and raises :class:`OutputError` naming the
folder; a temporary file left by a killed process is removed by :func:`remove_stale_temps`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO

from ..errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on a clean exit it replaces ``path``.

    >>> with atomic_open("out.yaml") as f:  # doctest: +SKIP
    ...     f.write("name: x\\n")
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports 'w' and 'wb', not {mode!r}")
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise OutputError(f"{target.parent}: cannot write {target.name} ({exc.strerror or exc})") from None
    try:
        # mkstemp creates the file 0600; give it the mode open() would (0666 less the umask), or
        # the existing file's mode when replacing one, so exported specs stay readable to others
        os.chmod(tmp, target.stat().st_mode & 0o777 if target.exists() else 0o666 & ~_umask())
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{target.parent}: cannot write {target.name} ({exc.strerror or exc})") from None
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as handle:
        handle.write(text)


def atomic_save(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write(binary_file)`` on a temporary file, then move it onto ``path``.

    Used with ``torch.save``: ``atomic_save(p, lambda f: torch.save(obj, f))``.
    """
    target = Path(path)
    try:
        with atomic_open(target, "wb") as handle:
            write(handle)
    except RuntimeError as exc:  # torch.save reports a failed write ("unexpected pos ...") as a RuntimeError
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise OutputError(f"{target.parent}: cannot write {target.name} ({first}); is the disk full?") from None


def remove_stale_temps(folder: str | os.PathLike[str], names: Iterable[str]) -> list[Path]:
    """Remove the temporary files that interrupted atomic writes of ``names`` left in ``folder``.

    Only call it for files that one process owns (a run folder's checkpoints): another process
    may be writing the same name right now elsewhere. Returns what was removed.
    """
    removed = []
    for name in names:
        for stale in Path(folder).glob(f".{name}.*.tmp"):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()
                removed.append(stale)
    return removed
