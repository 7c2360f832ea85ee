"""The spec-built FADNet++: blocks, correlation, the two networks and their assembly; checkpoints.

- :mod:`.blocks`, :mod:`.correlation`, :mod:`.networks`, :mod:`.fadnet` — the network;
- :mod:`.padding`    — pad any input to the size rule, run, crop back;
- :mod:`.checkpoint` — released and own checkpoints in, atomic checkpoints out;
- :mod:`.inference`  — a trained model from a spec and weights, checked together.
"""

from .fadnet import FADNet, build_model
from .padding import InputPadder, run_padded

__all__ = ["FADNet", "InputPadder", "build_model", "run_padded"]
