"""Every error the toolkit raises for something a user can act on, each with its exit status.

Library code raises these; a command (``python -m fadnet_nas.<verb>``) prints the message as one
line, ``error: <message>``, on stderr and exits with the class's :attr:`~FadnetError.exit_status`,
without a traceback. Anything else that escapes is a bug or a runtime failure.

Exit statuses: 0 ok, 1 the work failed (:data:`EXIT_FAILURE`), 2 bad usage or bad input
(:data:`EXIT_BAD_INPUT`, also argparse's own), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class FadnetError(Exception):
    """Base class of the errors a user can act on; the message is a single line.

    ``field`` names, in the library's own words, the setting or input the error is about (``"storage URL"``,
    ``"backend"``, ``"data"``), and the message starts with it (it is put in front when the message does not).
    A command shows the option that sets it instead (:mod:`fadnet_nas.cli.flags` maps one to the other), so
    a library user never reads a command-line flag they did not type.

    >>> str(FadnetError("two\\nlines"))
    'two lines'
    >>> error = FadnetError("'x' is not one of eager, compiled", field="backend")
    >>> str(error), error.field
    ("backend: 'x' is not one of eager, compiled", 'backend')
    """

    exit_status: int = EXIT_BAD_INPUT
    #: what the error is about, the words the message starts with (None: the message names it itself)
    field: str | None = None

    def __init__(self, message: str, field: str | None = None) -> None:
        text = " ".join(str(message).split())
        if field is not None:
            self.field = field
            if not text.startswith(field):
                text = f"{field}: {text}"
        super().__init__(text)


class UsageError(FadnetError):
    """A setting has a value that cannot be used (named first in the message, and in :attr:`~FadnetError.field`:
    a command names its option instead)."""


class SpecError(FadnetError):
    """A spec, search-space or schedule file, or a study's ``variants.json``, is malformed; the message names
    the file and the key."""


class ProfileError(FadnetError):
    """A device profile is malformed or unknown; the message names the file and the key."""


class CheckpointError(FadnetError):
    """A checkpoint does not fit the model it is loaded into, or cannot be read."""


class DataError(FadnetError):
    """A data set folder, image or ground-truth file is missing, corrupt or inconsistent."""


class CorruptSampleError(DataError):
    """One sample cannot be decoded (unreadable image, bad PFM, mismatched sizes).

    Raised while iterating, not when the data set is built, so a training loop can catch it,
    count it and move on to the next sample. ``path`` names the offending file.
    """

    def __init__(self, message: str, path: str = "") -> None:
        super().__init__(message)
        self.path = path


class OutputError(FadnetError):
    """A result cannot be written: the output folder is not writable, or the disk is full."""

    exit_status = EXIT_FAILURE


class OutputPathError(OutputError):
    """An output path names something a write must not replace: a FIFO, a device, a socket, a folder, or a
    symbolic link to nothing. Bad input, so exit status 2."""

    exit_status = EXIT_BAD_INPUT


class VerificationError(FadnetError):
    """A written result fails its own check: an exported model does not reproduce PyTorch's output, or its output
    is not finite."""

    exit_status = EXIT_FAILURE


class TrainingError(FadnetError):
    """Training cannot go on (a non-finite loss, a resume that does not match the run)."""

    exit_status = EXIT_FAILURE


class SearchError(FadnetError):
    """A search cannot go on or has nothing to show (e.g. no candidate meets the budget)."""

    exit_status = EXIT_FAILURE


class NoFeasibleCandidate(SearchError):
    """No trial of the study meets the latency budget."""


class CandidateFailed(SearchError):
    """One search candidate could not be scored (its training diverged, its EPE is not finite).

    The trial is recorded as failed and the search goes on; too many in a row stop it.
    """
