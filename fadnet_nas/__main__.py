"""``python -m fadnet_nas VERB ...`` (and the ``fadnet`` script): every command under one name.

``python -m fadnet_nas`` alone lists the commands; ``python -m fadnet_nas info --spec fadnet-t``
is ``python -m fadnet_nas.info --spec fadnet-t``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from .cli import VERBS, run
from .errors import EXIT_BAD_INPUT, EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: python -m fadnet_nas COMMAND [options]   (or fadnet-COMMAND, python -m fadnet_nas.COMMAND)\n")
        for verb, (_, summary) in VERBS.items():
            print(f"  {verb:9s} {summary}")
        print("\nCOMMAND --help explains each command's options.")
        return EXIT_OK if args else EXIT_BAD_INPUT
    verb = args[0]
    if verb not in VERBS:
        print(f"error: unknown command {verb!r}; commands: {', '.join(VERBS)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    command = importlib.import_module(VERBS[verb][0])
    return run(command.main, args[1:])


def console() -> None:
    """The ``fadnet`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    sys.exit(main())
