"""The shell every command shares: the verb table, the common options, one-line errors.

A command is a top-level module of :mod:`fadnet_nas` (or a package's ``__main__``) with a parser
and a ``main(argv) -> int``; it is run by :func:`run`, which turns a
:class:`~fadnet_nas.errors.FadnetError` into ``error: <message>`` on stderr and that error's
exit status, and Ctrl-C into exit status 130. Library code never imports this package.
"""

from .flags import FLAGS, command_message, flag_of
from .numbers import (
    Number,
    finite_positive_float,
    float_range,
    fraction,
    int_range,
    nonneg_float,
    nonneg_int,
    pixels,
    positive_int,
    seed,
)
from .options import (
    SUPERNET_OLD_SPELLINGS,
    SUPERNET_SETTINGS,
    Formatter,
    Parser,
    Reporter,
    add_common_arguments,
    add_deprecated_alias,
    add_export_arguments,
    add_runtime_arguments,
    add_spec_argument,
    add_supernet_arguments,
    parse_size,
    parser,
)
from .runner import VERBS, console, run

__all__ = [
    "FLAGS", "Formatter", "Number", "Parser", "Reporter", "SUPERNET_OLD_SPELLINGS", "SUPERNET_SETTINGS", "VERBS",
    "add_common_arguments", "add_deprecated_alias", "add_export_arguments", "add_runtime_arguments",
    "add_spec_argument", "add_supernet_arguments", "command_message", "console", "finite_positive_float", "flag_of",
    "float_range", "fraction", "int_range", "nonneg_float", "nonneg_int", "parse_size", "parser", "pixels",
    "positive_int", "run", "seed",
]
