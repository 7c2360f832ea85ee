"""The numbers a command accepts: one argparse ``type=`` per kind of value, each with its range.

Every numeric option of every command is one of these, so a value outside its range (``nan``,
``inf``, a negative count, a zero that means nothing) is refused while the command line is
parsed, in one line that names the option, and ``--help`` shows the range beside the default
(:class:`~fadnet_nas.cli.options.Formatter` reads :meth:`Number.describe`)::

    $ python -m fadnet_nas.search --budget-ms 66 --trials 0
    error: --trials: must be at least 1, got 0

>>> positive_int("4")
4
>>> positive_int("0")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: must be at least 1, got 0
>>> finite_positive_float("nan")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: must be a finite number, got 'nan'
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterator


class Number:
    """An argparse type: an integer or a finite float in ``[minimum, maximum]`` (``minimum`` excluded if
    ``above``, ``maximum`` if ``below``).

    ``describe()`` is the range in words, for ``--help``; ``value in number`` says whether a parsed value
    lies in it.
    """

    def __init__(self, kind: type, minimum: float | None = None, maximum: float | None = None, *,
                 above: bool = False, below: bool = False, name: str = "") -> None:
        if kind not in (int, float):
            raise TypeError(f"a Number is an int or a float, not {kind.__name__}")
        self.kind, self.minimum, self.maximum, self.above, self.below = kind, minimum, maximum, above, below
        self.__name__ = name or f"{kind.__name__} number"  # what argparse names in its own messages

    def __call__(self, text: str) -> int | float:
        value = self._parse(str(text).strip())
        if self.minimum is not None:
            if self.above and not value > self.minimum:
                raise argparse.ArgumentTypeError(f"must be greater than {_text(self.minimum)}, got {text}")
            if value < self.minimum:
                raise argparse.ArgumentTypeError(f"must be at least {_text(self.minimum)}, got {text}")
        if self.maximum is not None:
            if self.below and not value < self.maximum:
                raise argparse.ArgumentTypeError(f"must be less than {_text(self.maximum)}, got {text}")
            if value > self.maximum:
                raise argparse.ArgumentTypeError(f"must be at most {_text(self.maximum)}, got {text}")
        return value

    def _parse(self, text: str) -> int | float:
        if self.kind is int:
            try:
                return int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        return value

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.kind is int and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        if self.minimum is not None and (value <= self.minimum if self.above else value < self.minimum):
            return False
        return self.maximum is None or (value < self.maximum if self.below else value <= self.maximum)

    def describe(self) -> str:
        """The range in words: ``an integer >= 1``, ``a finite number > 0``, ``an integer in [1, 4]``."""
        what = "an integer" if self.kind is int else "a finite number"
        if self.minimum is not None and self.maximum is not None:
            return (f"{what} in {'(' if self.above else '['}{_text(self.minimum)}, {_text(self.maximum)}"
                    f"{')' if self.below else ']'}")
        if self.minimum is not None:
            return f"{what} {'>' if self.above else '>='} {_text(self.minimum)}"
        if self.maximum is not None:
            return f"{what} {'<' if self.below else '<='} {_text(self.maximum)}"
        return what

    def __repr__(self) -> str:
        return f"Number({self.describe()})"


#: counts that must be at least one (trials, steps, samples, repeats, batch size)
positive_int = Number(int, 1, name="positive integer")
#: counts where 0 is meaningful (workers, warm-up forwards, random subnets, "0: none")
nonneg_int = Number(int, 0, name="non-negative integer")
#: seeds: numpy and Optuna's samplers take 0 .. 2**32 - 1
seed = Number(int, 0, 2**32 - 1, name="seed")
#: image sizes in pixels; the bound keeps a typo from meaning 10**12 pixels, far above any real image
#: (whether a size fits in memory is checked where a command allocates it)
pixels = Number(int, 1, 2**20, name="size in pixels")
#: seconds, milliseconds, norms, factors: finite and above zero
finite_positive_float = Number(float, 0.0, above=True, name="positive number")
#: weights and exponents where 0 means "off": finite and not negative
nonneg_float = Number(float, 0.0, name="non-negative number")
#: a share of a whole that leaves some of it: [0, 1) (e.g. the warm-up share of a training's steps)
fraction = Number(float, 0.0, 1.0, below=True, name="fraction")


def _text(bound: float) -> str:
    """A bound as written: 4294967295, not 4.29497e+09; 0.5 as 0.5."""
    return str(int(bound)) if float(bound).is_integer() else f"{bound:g}"


def int_range(minimum: int, maximum: int | None = None) -> Number:
    """Integers in ``[minimum, maximum]`` (e.g. a training round, 1 to 4)."""
    return Number(int, minimum, maximum, name="integer")


def float_range(minimum: float, maximum: float | None = None, above: bool = False, below: bool = False) -> Number:
    """Finite floats in ``[minimum, maximum]`` (``minimum`` excluded if ``above``, ``maximum`` if ``below``)."""
    return Number(float, minimum, maximum, above=above, below=below, name="number")


def options(parser: argparse.ArgumentParser) -> Iterator[tuple[argparse.ArgumentParser, argparse.Action]]:
    """Every option of ``parser`` and of its sub-commands, as ``(the parser it belongs to, action)``.

    argparse keeps a parser's options in ``parser._actions`` only (it has no public listing), so
    this one wrapper reads it; ``tests/cli/test_numbers.py`` enumerates every command's numeric
    options through it and fails when argparse changes.
    """
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from options(sub)
        else:
            yield parser, action
