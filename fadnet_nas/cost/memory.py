"""Whether a forward can fit: a lower bound on the memory it needs, from shapes alone, and what the machine has.

A spec inside its bounds (ratios up to 64, 1024 base channels) at a size inside its bound can still
ask for more memory than any machine has: FADNet-T at 99968x99968 holds 240 GB of input alone, and an
E64 spec's widest convolution 154 GB of weights. Building it would end in an allocator traceback after
minutes. :func:`forward_bytes` prices it on PyTorch's ``meta`` device first (no data is allocated):

    weights + batch x (the two input views + the largest single tensor an operator writes)

at 4 bytes an element: memory the forward cannot do without, whatever the allocator reuses, so a
refusal on it is never wrong (the real peak is higher: skip connections stay alive, training keeps
every activation for the backward pass). :func:`memory_problem` compares it with the device's total
memory (:func:`machine_memory_bytes`).

>>> import fadnet_nas
>>> forward_bytes(fadnet_nas.variant("fadnet-t"), 576, 960) < 2**30
True
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import torch

from ..model import build_model
from ..spec import Spec, padded_size
from .layers import spec_costs

BYTES_PER_ELEMENT = 4  # fp32


def parameter_count(spec: Spec) -> int:
    """The parameters of ``spec``'s network, counted on the meta device (nothing is allocated)."""
    with torch.device("meta"):
        return sum(p.numel() for p in build_model(spec).parameters())


def forward_parts(spec: Spec, height: int, width: int, batch: int = 1) -> dict[str, int]:
    """The bytes of :func:`forward_bytes`, part by part: ``weights``, ``inputs`` and ``largest tensor``."""
    run_h, run_w = padded_size(height, width)
    largest = max((math.prod(layer.out_shape) for layer in spec_costs(spec, run_h, run_w).layers), default=0)
    inputs = 2 * spec.input_channels * run_h * run_w
    return {"weights": parameter_count(spec) * BYTES_PER_ELEMENT, "inputs": batch * inputs * BYTES_PER_ELEMENT,
            "largest tensor": batch * largest * BYTES_PER_ELEMENT}


def forward_bytes(spec: Spec, height: int, width: int, batch: int = 1) -> int:
    """A lower bound on the bytes an eval-mode fp32 forward of ``spec`` at ``height x width`` (padded to
    multiples of 64) and ``batch`` needs; see the module docstring."""
    return sum(forward_parts(spec, height, width, batch).values())


def machine_memory_bytes(device: torch.device | str = "cpu") -> int | None:
    """The total memory of ``device``: a CUDA device's, or the machine's physical memory; None if unknown."""
    device = torch.device(device)
    if device.type == "cuda":
        return int(torch.cuda.mem_get_info(device)[1])
    if device.type != "cpu":
        return None
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def available_memory_bytes() -> int | None:
    """The machine's memory available now (``MemAvailable``), or its total where that is not known."""
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return machine_memory_bytes("cpu")


def gigabytes(count: int) -> str:
    return f"{count / 1e9:.1f} GB"


def memory_problem(spec: Spec, height: int, width: int, batch: int = 1, device: torch.device | str = "cpu",
                   what: str = "a forward") -> str | None:
    """Why ``what`` of ``spec`` at ``height x width`` and ``batch`` cannot fit on ``device``, or None if it may."""
    have = machine_memory_bytes(device)
    if have is None:
        return None
    parts = forward_parts(spec, height, width, batch)
    need = sum(parts.values())
    if need <= have:
        return None
    run_h, run_w = padded_size(height, width)
    return (f"{what} of {spec.name} at {run_h}x{run_w}" + (f", batch {batch}," if batch != 1 else "")
            + f" needs at least {gigabytes(need)} ({', '.join(f'{k} {gigabytes(v)}' for k, v in parts.items())}), "
            f"more than the {gigabytes(have)} {torch.device(device).type} has")
