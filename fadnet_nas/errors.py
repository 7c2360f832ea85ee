"""Error types that the command-line tools turn into one-line messages.

Library code raises these for anything a user can fix (a malformed spec, a missing image,
a checkpoint that does not fit); the CLIs print ``error: <message>`` on stderr and exit with
status 2, without a traceback. Anything else is a bug or a runtime failure (exit status 1).
"""

from __future__ import annotations


class FadnetError(Exception):
    """Base class of the errors a user can act on; the message is a single line."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


class SpecError(FadnetError):
    """A spec or search-space file is malformed; the message names the file and the key."""


class CheckpointError(FadnetError):
    """A checkpoint does not fit the model it is loaded into, or cannot be read."""


class DataError(FadnetError):
    """A data set folder, image or ground-truth file is missing, corrupt or inconsistent."""
