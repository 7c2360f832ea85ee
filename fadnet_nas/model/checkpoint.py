"""Loading released FADNet++ checkpoints (and our own) into a spec-built model.

Released checkpoints are ``torch.save``'d dicts whose ``state_dict`` keys carry the
``module.`` prefix of ``nn.DataParallel``; some tools wrap the weights in ``model`` instead.
Our own checkpoints add the spec and training state beside ``state_dict``.
"""

from __future__ import annotations

import os
import pickle
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..errors import CheckpointError
from ..files import atomic_save
from ..spec import Spec, spec_from_dict

_WRAPPERS = ("state_dict", "model", "model_state_dict", "net")
_PREFIXES = ("module.", "_orig_mod.")


_UNSAFE_GLOBAL = re.compile(r"(?:GLOBAL|global) ([\w.]+)")


def read_checkpoint(path: str | os.PathLike[str], trust: bool = False) -> dict[str, Any]:
    """Read a checkpoint file onto the CPU; a missing, unreadable or unsafe file is a CheckpointError.

    Checkpoints are read with ``torch.load(weights_only=True)``: tensors and plain data (dicts,
    lists, numbers, strings), which is all that released FADNet++ checkpoints and ours hold. A
    pickle that names any other Python object could run code while it loads, so it is refused;
    ``trust=True`` (the commands' ``--trust-checkpoint``) loads it anyway, for files whose source
    you trust.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=not trust)
    except pickle.UnpicklingError as exc:
        culprit = _UNSAFE_GLOBAL.search(str(exc))
        if culprit and not trust:
            raise CheckpointError(
                f"{path}: refused: it holds the Python object {culprit.group(1)}, not only tensors and plain data, "
                "and loading it could run code; load it as trusted only if you trust where the file came from"
            ) from None
        raise CheckpointError(f"{path}: not a readable PyTorch checkpoint ({_first_line(exc)})") from None
    except Exception as exc:  # a corrupt file raises nearly any exception type from the unpickler or the zip reader
        raise CheckpointError(f"{path}: not a readable PyTorch checkpoint ({type(exc).__name__}: {_first_line(exc)})") from None
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"{path}: expected a dict of tensors or a dict with 'state_dict'")
    return dict(obj)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:200] if text else type(exc).__name__


def extract_state_dict(obj: Mapping[str, Any], source: str = "<checkpoint>") -> dict[str, torch.Tensor]:
    """The bare ``state_dict`` inside a checkpoint, with wrapper keys and prefixes removed."""
    for key in _WRAPPERS:
        if key in obj and isinstance(obj[key], Mapping):
            obj = obj[key]
            break
    state = {}
    for name, value in obj.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{source}: entry {name!r} is not a tensor; is this a checkpoint?")
        for prefix in _PREFIXES:
            while name.startswith(prefix):
                name = name[len(prefix):]
        state[name] = value
    return state


def _listing(names: list[str], limit: int = 4) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def load_checkpoint(model: nn.Module, checkpoint: str | os.PathLike[str] | Mapping[str, Any],
                    trust: bool = False, source: str | None = None) -> dict[str, Any]:
    """Load a released FADNet++ checkpoint, or one of ours, into ``model``.

    Returns the whole checkpoint dict (epoch, spec, …) for callers that want more than the
    weights. Raises :class:`CheckpointError` naming missing, unexpected and mis-shaped tensors,
    and for files that are not tensors and plain data (see :func:`read_checkpoint`; ``trust``).
    ``source`` names a checkpoint passed as a dict (already read) in those errors.

    >>> import fadnet_nas
    >>> model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    >>> fadnet_nas.load_checkpoint(model, "fadnet-t.pth")  # doctest: +SKIP
    """
    if isinstance(checkpoint, Mapping):
        source, obj = source or "<checkpoint>", dict(checkpoint)
    else:
        source, obj = str(checkpoint), read_checkpoint(checkpoint, trust)
    state = extract_state_dict(obj, source)
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    misshaped = [
        f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}"
        for k in own if k in state and state[k].shape != own[k].shape
    ]
    problems = []
    if missing:
        problems.append(f"{len(missing)} missing ({_listing(missing)})")
    if unexpected:
        problems.append(f"{len(unexpected)} unexpected ({_listing(unexpected)})")
    if misshaped:
        problems.append(f"{len(misshaped)} mis-shaped (checkpoint vs model: {_listing(misshaped)})")
    if problems:
        name = getattr(getattr(model, "spec", None), "name", type(model).__name__)
        raise CheckpointError(f"{source}: does not fit spec {name!r}: " + "; ".join(problems))
    model.load_state_dict(state, strict=True)
    return obj


def check_recorded_spec(checkpoint: Mapping[str, Any], spec: Spec, source: str = "<checkpoint>") -> None:
    """Raise :class:`CheckpointError` if ``checkpoint`` records a spec of another network than ``spec``.

    Ours record their spec; released checkpoints carry none, and only their tensor names and
    shapes can be checked (by :func:`load_checkpoint`).
    """
    recorded = checkpoint.get("spec")
    if not isinstance(recorded, Mapping):
        return
    trained = spec_from_dict(recorded, source=f"{source}: spec")
    if trained.content_hash != spec.content_hash:
        raise CheckpointError(f"{source}: holds weights of spec {trained.name!r} ({trained.content_hash}), "
                              f"not of {spec.name!r} ({spec.content_hash})")


def save_checkpoint(path: str | os.PathLike[str], model: nn.Module, **extra: Any) -> None:
    """Write ``{'state_dict', 'spec', **extra}`` atomically; the spec makes it self-describing."""
    module = getattr(model, "module", model)  # DistributedDataParallel wraps the model
    payload: dict[str, Any] = {"state_dict": module.state_dict()}
    spec = getattr(module, "spec", None)
    if spec is not None:
        payload["spec"] = spec.to_dict()
    payload.update(extra)
    atomic_save(path, lambda handle: torch.save(payload, handle))
