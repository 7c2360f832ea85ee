"""The compiled backend's kernel library: ``thin_conv.cpp`` built once per source, compiler and CPU, then loaded.

The library is built on first use with the C++ compiler that ``torch.compile`` also needs on the CPU (``$CXX``,
else ``g++``), with ``-O3 -march=native -fopenmp``, and cached under ``$FADNET_NAS_CACHE`` (default
``~/.cache/fadnet_nas``) by a hash of its source, the compiler and the CPU; it is loaded only after its SHA-256
matches the record of its build (:mod:`.kernel_cache`: the folder must be ours, builds take turns on a file lock).
Where there is no compiler or the build fails, :func:`library` is None after one warning, and the operators of
:mod:`.kernels` compute with torch's own.

Each C signature is declared once, in ``thin_conv.cpp``: :func:`signatures` reads the ctypes argument types from
its prototypes.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import re
import shutil
import subprocess
import threading
import warnings
from pathlib import Path

from .kernel_cache import cached_library, trusted_folder

SOURCE = Path(__file__).with_name("thin_conv.cpp")
FLAGS = ("-O3", "-march=native", "-fopenmp", "-shared", "-fPIC", "-std=c++17")


class Piece(ctypes.Structure):
    """One input of a convolution that reads several tensors as one: its data, strides and channels."""

    _fields_ = [("data", ctypes.c_void_p), ("sb", ctypes.c_int64), ("sc", ctypes.c_int64), ("sy", ctypes.c_int64),
                ("sx", ctypes.c_int64), ("channels", ctypes.c_int32)]


#: C parameter types of thin_conv.cpp's ``extern "C"`` functions -> ctypes (every pointer but a Piece table is a
#: tensor's data or strides, passed as its address)
_C_TYPES = {"int": ctypes.c_int, "float": ctypes.c_float, "const Piece*": ctypes.POINTER(Piece), "void": None}
_PROTOTYPE = re.compile(r"^(int|void) (fadnet_\w+)\(([^)]*)\)\s*\{", re.MULTILINE)


def signatures(source: str) -> dict[str, tuple[type | None, list[type]]]:
    """``{function: (return type, argument types)}`` of every ``fadnet_*`` function ``source`` defines, read from its
    prototypes: the one declaration of each signature is the C++ one, and ctypes gets it from there."""
    table = {}
    for result, name, params in _PROTOTYPE.findall(source):
        types = []
        for param in filter(None, (" ".join(p.split()) for p in params.split(","))):
            kind = param.rsplit(" ", 1)[0].replace(" *", "*")
            types.append(_C_TYPES[kind] if kind in _C_TYPES else ctypes.c_void_p if kind.endswith("*") else None)
            if types[-1] is None:
                raise RuntimeError(f"{SOURCE.name}: {name}: no ctypes type for {param!r}")
        table[name] = (_C_TYPES[result], types)
    return table


_LOCK = threading.Lock()
_LIBRARY: ctypes.CDLL | None = None
_TRIED = False


def cache_dir() -> Path:
    root = os.environ.get("FADNET_NAS_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache",
                                                              "fadnet_nas")
    return Path(root) / "kernels"


def _cpu_identity() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    keep = [line for line in lines if line.startswith(("model name", "flags"))][:2]
    return "\n".join(keep)


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CXX", "g++"))


def _digest(cxx: str) -> str:
    """What names a build: the source, the flags, the compiler's version and the CPU."""
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout
    return hashlib.sha256(b"\0".join([SOURCE.read_bytes(), " ".join(FLAGS).encode(), version.encode(),
                                      _cpu_identity().encode(), platform.machine().encode()])).hexdigest()[:20]


def _required_compiler() -> str:
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError(f"no C++ compiler ({os.environ.get('CXX', 'g++')}) on PATH")
    return cxx


def library_path() -> Path:
    """Where the cache keeps the library for this source, compiler and CPU (built or not); needs a compiler."""
    return cache_dir() / f"thin_conv-{_digest(_required_compiler())}.so"


def build(force: bool = False) -> Path:
    """Compile ``thin_conv.cpp`` into the cache unless a checked build is there; return the library's path.

    The cache's rules (:mod:`.kernel_cache`): a folder that is not ours is replaced by a private one for
    this process (one warning); a cached file is used only when its SHA-256 matches the record of its build,
    and rebuilt otherwise; processes building at once take turns on a file lock. Raises ``RuntimeError``
    with the compiler's message when there is no compiler or the build fails.
    """
    cxx = _required_compiler()
    name = library_path().name
    folder = trusted_folder(cache_dir())

    def compile_to(out: Path) -> None:
        result = subprocess.run([cxx, *FLAGS, str(SOURCE), "-o", str(out)], capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"{cxx} failed on {SOURCE.name}: {result.stderr.strip().splitlines()[-1:] or result.returncode}")

    try:
        return cached_library(folder, name, compile_to, force)
    except OSError as exc:
        raise RuntimeError(f"kernel cache {folder}: {exc.strerror or exc}") from None


def library() -> ctypes.CDLL | None:
    """The loaded kernel library, built on first call; None (after one warning) where it cannot be."""
    global _LIBRARY, _TRIED
    with _LOCK:
        if not _TRIED:
            _TRIED = True
            try:
                lib = ctypes.CDLL(str(build()))
                for name, (result, arguments) in signatures(SOURCE.read_text()).items():
                    function = getattr(lib, name)
                    function.restype, function.argtypes = result, arguments
                _LIBRARY = lib
            except (RuntimeError, OSError, AttributeError) as error:  # AttributeError: a symbol is missing
                warnings.warn(f"thin convolution kernel unavailable, using torch's convolution instead: {error}", stacklevel=2)
        return _LIBRARY


def kernel_available() -> bool:
    return library() is not None
