"""What a run records of where its weights and random numbers came from.

The init file a run starts from (path and SHA-256), the global generators' states (saved in
``last.pth`` as tensors and plain data, so ``weights_only`` loading reads them) and a checksum
of the parameters, which DDP ranks compare (:func:`rank_checksums`).
"""

from __future__ import annotations

import hashlib
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from ..model.checkpoint import check_recorded_spec, load_checkpoint, read_checkpoint
from ..spec import Spec


def rng_state() -> dict[str, Any]:
    """The global generators' states as tensors and plain data (what ``weights_only`` loading reads)."""
    name, key, pos, has_gauss, cached = np.random.get_state()
    numpy_state = {"name": str(name), "key": torch.from_numpy(np.asarray(key, dtype=np.int64)), "pos": int(pos),
                   "has_gauss": int(has_gauss), "cached_gaussian": float(cached)}
    state = {"python": random.getstate(), "numpy": numpy_state, "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    n = state["numpy"]
    np.random.set_state((n["name"], n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def file_digest(path: str | Path) -> str:
    """The first 16 hex digits of the SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def load_init(model: torch.nn.Module, path: str | Path, spec: Spec, trust: bool = False) -> dict[str, str]:
    """Load the weights of checkpoint ``path`` into ``model`` (built from ``spec``); returns the record
    ``{"path", "sha256"}`` a run keeps of it.

    A checkpoint that records a spec of another network is refused, naming both specs and hashes;
    one that does not fit ``model`` is refused naming its missing and mis-shaped tensors (each a
    one-line :class:`~fadnet_nas.errors.CheckpointError` that names the file).
    """
    state = read_checkpoint(path, trust)
    check_recorded_spec(state, spec, str(path))
    load_checkpoint(model, state, source=str(path))
    return {"path": str(path), "sha256": file_digest(path)}


def describe_init(record: dict[str, str] | None) -> str:
    return f"{record['path']} (sha256 {record['sha256']})" if record else "the seed's random weights"


def weights_checksum(model: torch.nn.Module) -> str:
    """SHA-256 of the parameters: equal on every rank after DDP steps.

    Buffers (BatchNorm running statistics) are left out: each rank updates its own in its
    forward, and DistributedDataParallel re-broadcasts rank 0's before every forward, which
    are also the ones rank 0 saves.
    """
    h = hashlib.sha256()
    for name, tensor in sorted(model.named_parameters()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def rank_checksums(model: torch.nn.Module, world_size: int) -> list[str]:
    """Every rank's :func:`weights_checksum` of ``model``, in rank order (under DDP, a collective every rank calls)."""
    checksum = weights_checksum(model)
    if world_size == 1:
        return [checksum]
    gathered: list[str | None] = [None] * world_size
    dist.all_gather_object(gathered, checksum)
    return [str(c) for c in gathered]
