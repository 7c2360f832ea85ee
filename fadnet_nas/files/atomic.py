"""Atomic file writes: a temporary file beside the target, then ``os.replace``.

Checkpoints, specs and exports go through here so that an interrupted run never leaves a
half-written file where a complete one is expected. The rules every write follows:

- **Only regular files are replaced.** A path that exists and is a FIFO, a character or block
  device, a socket or a folder is refused with :class:`OutputPathError` (exit 2) before anything
  is written: ``-o /dev/null`` never replaces ``/dev/null``.
- **Symbolic links are written through.** A link to a regular file (or to a name that does not
  exist yet in an existing folder) keeps being a link: the new content replaces its *target*,
  atomically, with the temporary file beside the target. A link to anything else is refused as
  above, and so is a link to nothing (whose target folder does not exist).
- **Every write is checked.** A write, flush, ``fsync`` or rename that fails (a full disk,
  ENOSPC; a folder that is not writable) removes the temporary file, leaves whatever stood at the
  path untouched, and raises :class:`OutputError` (exit 1) naming the folder.

A temporary file left by a killed process is removed by :func:`remove_stale_temps`.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO

from ..errors import OutputError, OutputPathError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def write_target(path: str | os.PathLike[str]) -> Path:
    """The file a write to ``path`` replaces: ``path`` itself, or the target of a symbolic link at ``path``.

    Raises :class:`OutputPathError` when that is something other than a regular file (a FIFO, a
    device, a socket, a folder) or a link whose target's folder does not exist; nothing is touched.

    >>> write_target("/dev/null")  # doctest: +SKIP
    OutputPathError: /dev/null: is a character device, not a regular file; refusing to replace it
    """
    given = Path(path)
    try:
        info = os.lstat(given)
    except FileNotFoundError:
        return given
    except OSError as exc:
        raise OutputError(f"{given}: cannot write there ({exc.strerror or exc})") from None
    target = given
    if stat.S_ISLNK(info.st_mode):
        target = Path(os.path.realpath(given))
        try:
            info = os.stat(target)
        except FileNotFoundError:
            if target.parent.is_dir():
                return target  # a link to a new file: written through, as open() would
            raise OutputPathError(f"{given}: is a symbolic link to {target}, whose folder does not exist") from None
        except OSError as exc:
            raise OutputPathError(f"{given}: is a symbolic link that cannot be followed ({exc.strerror or exc})") from None
    if not stat.S_ISREG(info.st_mode):
        via = f" (through the symbolic link {given})" if target != given else ""
        raise OutputPathError(f"{target}{via}: is {_kind(info.st_mode)}, not a regular file; refusing to replace it")
    return target


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path`` (beside a symbolic link's target); on a clean exit it replaces that file.

    See the module's rules: only a regular file (or nothing) is replaced, and a failed write
    leaves no file behind.

    >>> with atomic_open("out.yaml") as f:  # doctest: +SKIP
    ...     f.write("name: x\\n")
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports 'w' and 'wb', not {mode!r}")
    target = write_target(path)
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
        write_target(target)  # still a regular file (or nothing): never rename over what appeared meanwhile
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
