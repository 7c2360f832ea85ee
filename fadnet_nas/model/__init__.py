"""The spec-built FADNet++: blocks, correlation, the two networks and their assembly."""

from .fadnet import FADNet, build_model
from .padding import InputPadder

__all__ = ["FADNet", "InputPadder", "build_model"]
