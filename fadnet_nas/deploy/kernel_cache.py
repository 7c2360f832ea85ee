"""The cache of compiled kernel libraries: trusted only when it is ours, each file checked before it is loaded.

Loading a shared object runs its code (its constructors run at ``dlopen``), so a library is loaded from the
cache only under these rules:

- **The folder is ours.** :func:`trusted_folder` creates it ``0700``. A folder owned by another user, or
  writable by group or others, is not used (as ssh and pip treat such folders): one warning, and the
  libraries of this process are built into a private temporary folder instead (removed at exit).
- **The file is the one a build of ours produced.** After a successful build the library's SHA-256 is
  written beside it (``<name>.sha256``, atomically). :func:`cached_library` loads nothing itself; it returns
  a path only after checking that the file is a regular file owned by this user, not writable by others, and
  that its SHA-256 matches the record. A file that fails (planted, truncated, garbage, no record) is
  rebuilt, never returned as is.
- **One build at a time.** Checking and building hold an exclusive ``fcntl`` lock on ``<name>.lock`` in the
  folder, so processes that start together on an empty cache build the library once and all use that file.

>>> folder = trusted_folder(Path("~/.cache/fadnet_nas/kernels").expanduser())  # doctest: +SKIP
>>> cached_library(folder, "thin_conv-ab12.so", lambda out: compile_to(out))  # doctest: +SKIP
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import hashlib
import os
import shutil
import stat
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

from ..files import atomic_write_text

RECORD_SUFFIX = ".sha256"
_PRIVATE: dict[Path, Path] = {}


def _untrusted_reason(info: os.stat_result) -> str | None:
    if info.st_uid != os.getuid():
        return f"owned by uid {info.st_uid}, not by this user (uid {os.getuid()})"
    writers = [who for bit, who in ((stat.S_IWGRP, "its group"), (stat.S_IWOTH, "others")) if info.st_mode & bit]
    if writers:
        return f"writable by {' and '.join(writers)} (mode {stat.S_IMODE(info.st_mode):o})"
    return None


def folder_problem(folder: Path) -> str | None:
    """Why ``folder`` cannot be trusted to hold code this process loads, or None when it can."""
    try:
        info = os.lstat(folder)
    except OSError as exc:
        return f"cannot be inspected ({exc.strerror or exc})"
    if stat.S_ISLNK(info.st_mode):
        try:
            info = os.stat(folder)
        except OSError as exc:
            return f"is a symbolic link that cannot be followed ({exc.strerror or exc})"
    if not stat.S_ISDIR(info.st_mode):
        return "is not a folder"
    return _untrusted_reason(info)


def _private_folder(untrusted: Path) -> Path:
    if untrusted not in _PRIVATE:
        folder = Path(tempfile.mkdtemp(prefix="fadnet_nas-kernels-"))  # 0700, ours
        atexit.register(shutil.rmtree, folder, True)
        _PRIVATE[untrusted] = folder
    return _PRIVATE[untrusted]


def trusted_folder(folder: Path) -> Path:
    """``folder``, created ``0700`` if missing, when it is ours and only we may write to it; otherwise (one
    warning per folder and process) a private temporary folder that stands in for it in this process."""
    if folder in _PRIVATE:
        return _PRIVATE[folder]
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        folder.mkdir(mode=0o700, exist_ok=True)
    except OSError:
        pass  # reported below as a folder that cannot be inspected or is not a folder
    problem = folder_problem(folder)
    if problem is None:
        return folder
    private = _private_folder(folder)
    warnings.warn(f"kernel cache {folder}: {problem}, so it is not trusted to hold code this process loads; building "
                  f"into {private} for this process instead (make the folder yours and not writable by others, "
                  "e.g. chmod go-w, or set FADNET_NAS_CACHE)", stacklevel=3)
    return private


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def record_path(library: Path) -> Path:
    return library.with_name(library.name + RECORD_SUFFIX)


def check_library(library: Path) -> str | None:
    """Why ``library`` must not be loaded, or None when it is the file its recorded build produced."""
    try:
        info = os.lstat(library)
    except FileNotFoundError:
        return "not built yet"
    except OSError as exc:
        return f"cannot be inspected ({exc.strerror or exc})"
    if not stat.S_ISREG(info.st_mode):
        return "is not a regular file"
    reason = _untrusted_reason(info)
    if reason:
        return reason
    try:
        recorded = record_path(library).read_text(encoding="ascii").split()
    except (OSError, UnicodeDecodeError):
        return f"has no readable {RECORD_SUFFIX} record of its build"
    try:
        actual = sha256_of(library)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if not recorded or recorded[0] != actual:
        return f"its SHA-256 {actual[:12]}... does not match the record of its build"
    return None


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def cached_library(folder: Path, name: str, compile_to: Callable[[Path], None], force: bool = False) -> Path:
    """The checked library ``folder/name``, built with ``compile_to(path)`` first when it is missing, fails
    :func:`check_library`, or ``force``; the build and its SHA-256 record are written atomically, under the lock.

    ``folder`` should come from :func:`trusted_folder`. Raises what ``compile_to`` raises when the build fails.
    """
    library = folder / name
    with _locked(folder / (name + ".lock")):
        if not force and check_library(library) is None:
            return library
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
        os.close(fd)
        try:
            compile_to(Path(tmp))
            os.chmod(tmp, 0o755 & ~_umask())
            digest = sha256_of(Path(tmp))
            with contextlib.suppress(FileNotFoundError):
                os.unlink(record_path(library))  # no window in which an old record vouches for the new file
            os.replace(tmp, library)
            atomic_write_text(record_path(library), f"{digest}  {name}\n")
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        problem = check_library(library)
        if problem is not None:  # e.g. the build wrote elsewhere than asked
            raise RuntimeError(f"{library}: {problem} right after its build")
    return library


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
