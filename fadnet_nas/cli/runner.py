"""Running a command: the verb table, exit statuses, errors as one line on stderr."""

from __future__ import annotations

import ctypes
import os
import platform
import sys
from collections.abc import Callable, Sequence

from ..errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, FadnetError
from .flags import command_message

#: Every command: its module (``python -m`` runs it, without ``.__main__``) and what it does; the
#: console script ``fadnet-<verb>`` and ``python -m fadnet_nas <verb>`` run the same ``main``.
VERBS: dict[str, tuple[str, str]] = {
    "info": ("fadnet_nas.info", "what a spec costs: parameters, MACs, activations, latency"),
    "train": ("fadnet_nas.train", "train a spec with the four-round schedule"),
    "evaluate": ("fadnet_nas.evaluate", "score trained weights on stereo benchmarks"),
    "predict": ("fadnet_nas.predict", "disparity of your own stereo pair"),
    "search": ("fadnet_nas.search.__main__", "latency-constrained search over a space of specs (Optuna)"),
    "export": ("fadnet_nas.export.__main__", "re-export a study's best.yaml, Pareto variants and plot"),
    "profile": ("fadnet_nas.profile", "measure a device and write its latency profile"),
    "data": ("fadnet_nas.data.__main__", "stereo data tools (preview samples as PNG files)"),
    "supernet": ("fadnet_nas.supernet.__main__", "train a weight-sharing supernet and score subnets of it"),
    "deploy": ("fadnet_nas.deploy.__main__", "export a spec (and its weights) for deployment: ONNX, checked by ONNX Runtime"),
}

Main = Callable[[Sequence[str] | None], int]

#: oneDNN's primitive cache capacity every command runs with (oneDNN's default is 1024). A supernet's sandwich step
#: runs three of its subnets' convolutions, each shape a forward, a backward-data and a backward-weights primitive: the
#: main job's 20 pairs need a few thousand, and at 1024 oneDNN compiled about 140 of them again every step (6,810
#: primitives made in 35 steps against 1,848 with this capacity; the step 1.10x faster on the AVX2 VM, the same losses
#: to the bit). Memory stays as it was (about 1.1 GB at its peak either way).
ONEDNN_PRIMITIVE_CACHE = 16384

#: glibc malloc settings every command runs with (``mallopt``): blocks up to this size (glibc's largest mmap
#: threshold) come from the heap, never from a fresh mapping, and freed memory goes back to the system only past
#: :data:`MALLOC_TRIM_THRESHOLD`. With glibc's defaults a supernet's sandwich step gave its tensors of several MB
#: (the subnets' weight slices, the supernet's gradients) back to the system after each step and took them again
#: on the next, touching every page anew: 9,200-11,200 page faults and 31-45 ms of system time a step, against
#: 0-260 and 8-16 ms with these; its wall time stayed within the VM's spread (``benchmarks/README.md``, "The
#: step's last small costs"). The values are the same to the bit: only where memory comes from changes.
MALLOC_MMAP_THRESHOLD = 32 << 20
MALLOC_TRIM_THRESHOLD = 1 << 30
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h


def prepare_process() -> None:
    """What every command sets before its first convolution: oneDNN's primitive cache at :data:`ONEDNN_PRIMITIVE_CACHE`
    entries, unless ``ONEDNN_PRIMITIVE_CACHE_CAPACITY`` (or oneDNN's older ``DNNL_`` name) is set already, which
    wins. oneDNN reads it when it makes its first primitive, so a process that ran a convolution before keeps its
    capacity. And glibc's malloc keeps freed memory for reuse (:func:`keep_freed_memory`)."""
    if "ONEDNN_PRIMITIVE_CACHE_CAPACITY" not in os.environ and "DNNL_PRIMITIVE_CACHE_CAPACITY" not in os.environ:
        os.environ["ONEDNN_PRIMITIVE_CACHE_CAPACITY"] = str(ONEDNN_PRIMITIVE_CACHE)
    keep_freed_memory()


def keep_freed_memory() -> bool:
    """glibc's malloc set to keep what a process frees for its next allocations (:data:`MALLOC_MMAP_THRESHOLD`,
    :data:`MALLOC_TRIM_THRESHOLD`), unless ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` (glibc's own
    variables) or ``GLIBC_TUNABLES`` are set, which win. Whether it was set: not on another C library or system."""
    if any(name in os.environ for name in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")):
        return False
    if sys.platform != "linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    # mallopt returns 1 on success; the mmap threshold first, which also stops glibc moving both with each free
    return bool(libc.mallopt(_M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD))


def run(main: Main, argv: Sequence[str] | None = None) -> int:
    """Run a command's ``main``; user errors print one line on stderr (naming the option where the library named
    a field: :mod:`.flags`) and return their exit status, and so do usage errors (argparse's exit, status 2;
    ``--help`` returns 0). The process is prepared first (:func:`prepare_process`)."""
    prepare_process()
    try:
        return main(argv)
    except SystemExit as exc:  # argparse has printed its line (or the help) already
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_BAD_INPUT)
    except FadnetError as exc:
        print(f"error: {command_message(exc)}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def console(main: Main) -> Callable[[], None]:
    """The entry point of a console script (and of ``python -m``) for ``main``."""
    def entry() -> None:
        raise SystemExit(run(main))
    return entry
