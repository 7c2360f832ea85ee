"""Which command-line option sets which thing the library names: the one table from one to the other.

Library errors name what they are about in the library's own words (``"storage URL"``, ``"backend"``,
``"data"``) and carry it as :attr:`~fadnet_nas.errors.FadnetError.field`; a command's user typed an option,
so :func:`~fadnet_nas.cli.run` shows the error with the option in the field's place::

    storage URL: 'x' is not a database URL ...   (the library)
    --storage: 'x' is not a database URL ...     (python -m fadnet_nas.search --storage x)

Where a command passes a thing of its own to a library function (a second device, other data), it names it
with its own words (``resolve_device(value, what="proxy device")``), and this table says which option that is.
"""

from __future__ import annotations

from ..errors import FadnetError

#: the library's word for a setting -> the option(s) that set it, in every command that has them
FLAGS: dict[str, str] = {
    "accuracy": "--accuracy",
    "backend": "--backend",
    "batch helpers": "--batch-helpers",
    "calibration pairs": "--calibration",
    "data": "--data",
    "device": "--device",
    "held-out pairs": "--holdout",
    "latency model": "--model",
    "max ratios": "--max-ratios",
    "output": "--out",
    "PFM output": "--pfm",
    "PNG16 output": "--png16",
    "precision": "--precision",
    "proxy crop": "--proxy-height/--proxy-width",
    "proxy data": "--proxy-data",
    "proxy device": "--proxy-device",
    "sampler": "--sampler",
    "schedule": "--schedule",
    "size": "--height/--width",
    "storage URL": "--storage",
    "study name": "--study-name",
    "supernet device": "--supernet-device",
    "supernet max ratios": "--supernet-max-ratios",
    "synthetic size": "--synthetic-size",
    "target device": "--target",
    "training crop": "--train-height/--train-width",
    "variant names": "--names",
}


def flag_of(field: str) -> str | None:
    """The option that sets ``field`` (None: no command option does)."""
    return FLAGS.get(field)


def command_message(error: FadnetError) -> str:
    """``error``'s message as a command shows it: the option in place of the field's name."""
    text = str(error)
    flag = flag_of(error.field) if error.field else None
    if flag is None or not text.startswith(error.field):
        return text
    return flag + text[len(error.field):]
