"""Typed argparse values: every numeric option of ``fpc`` is checked where it is parsed.

A :class:`Number` is an argparse ``type`` that refuses what is not a finite number in its
range (``--iterations 0``, ``--sigma-upper nan``, ``--margin 1e9``) with argparse's own
one-line error, and knows its range in words (``range_text``) so that ``--help`` shows it
(:class:`FpcArgumentParser.add_argument` appends it). :func:`device` checks a torch device
name the same way.
"""

from __future__ import annotations

import argparse
import math
import re
import sys

MAX_SEED = 2**32 - 1  # numpy's and torch's seed range


class Number:
    """An argparse ``type``: an int (``integer=True``) or a finite float in
    ``[low, high]`` (``low_open``/``high_open`` exclude the bound; None: unbounded)."""

    def __init__(
        self,
        integer: bool,
        low: float | None = None,
        high: float | None = None,
        *,
        low_open: bool = False,
        high_open: bool = False,
    ) -> None:
        self.integer = integer
        self.low, self.high = low, high
        self.low_open, self.high_open = low_open, high_open
        self.__name__ = "integer" if integer else "number"  # argparse names the type by it

    @property
    def range_text(self) -> str:
        """The accepted values in words, e.g. ``an integer >= 1`` or ``a number in (0, 1]``."""
        what = "an integer" if self.integer else "a number"
        if self.low is not None and self.high is not None:
            left = "(" if self.low_open else "["
            right = ")" if self.high_open else "]"
            return f"{what} in {left}{_fmt(self.low)}, {_fmt(self.high)}{right}"
        if self.low is not None:
            return f"{what} {'>' if self.low_open else '>='} {_fmt(self.low)}"
        if self.high is not None:
            return f"{what} {'<' if self.high_open else '<='} {_fmt(self.high)}"
        return f"a finite {what[2:].strip()}" if not self.integer else what

    def __call__(self, text: str) -> int | float:
        try:
            value = float(text) if not self.integer else _parse_int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {self.range_text}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not {self.range_text}")
        if not self.contains(value):
            raise argparse.ArgumentTypeError(f"{text} is out of range: use {self.range_text}")
        return value

    def contains(self, value: float) -> bool:
        """True where ``value`` lies in the range."""
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return False
        return True


def _parse_int(text: str) -> int:
    """An integer written as ``12`` or ``1e3`` (a whole number), never ``1.5``."""
    text = text.strip()
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    value = float(text)
    if math.isfinite(value) and value == int(value) and abs(value) < 2**53:
        return int(value)
    raise ValueError(text)


def _fmt(value: float) -> str:
    if float(value).is_integer() and abs(value) < 1e16:
        return str(int(value))
    return f"{value:g}"


def positive_int(high: int) -> Number:
    """An integer in [1, high]."""
    return Number(True, 1, high)


def nonneg_int(high: int) -> Number:
    """An integer in [0, high]."""
    return Number(True, 0, high)


def int_range(low: int, high: int) -> Number:
    """An integer in [low, high]."""
    return Number(True, low, high)


def positive_float(high: float) -> Number:
    """A finite number in (0, high]."""
    return Number(False, 0, high, low_open=True)


def nonneg_float(high: float) -> Number:
    """A finite number in [0, high]."""
    return Number(False, 0, high)


def finite_float(low: float | None = None, high: float | None = None) -> Number:
    """A finite number in [low, high] (a bound of None: none on that side)."""
    return Number(False, low, high)


FRACTION = Number(False, 0, 1)  # a probability or share, in [0, 1]
SEED = nonneg_int(MAX_SEED)
THREADS = nonneg_int(1024)

DEVICE_PATTERN = re.compile(r"auto|cpu|mps|cuda(:\d+)?")


def device(text: str) -> str:
    """A torch device name: auto, cpu, mps, cuda or cuda:N."""
    if not DEVICE_PATTERN.fullmatch(text.strip().lower()):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a device; use auto, cpu, cuda, cuda:N or mps"
        )
    return text.strip().lower()


device.__name__ = "device"


class FpcArgumentParser(argparse.ArgumentParser):
    """argparse with FPC's one-line errors (``fpc: error: ...; see fpc CMD --help``, exit
    2) and the range of every :class:`Number` option appended to its ``--help`` text."""

    def add_argument(self, *args, **kwargs):
        kind = kwargs.get("type")
        if isinstance(kind, Number) and kwargs.get("help") is not argparse.SUPPRESS:
            text = kwargs.get("help") or ""
            kwargs["help"] = f"{text} [{kind.range_text}]".strip()
        elif kind is device and kwargs.get("help") is None:
            kwargs["help"] = "auto (CUDA, MPS, CPU), cpu, cuda, cuda:N or mps"
        return super().add_argument(*args, **kwargs)

    def error(self, message: str):
        """One line on stderr, then exit status 2 (argparse's usage errors)."""
        print(f"fpc: error: {message}; see `{self.prog} --help`", file=sys.stderr)
        sys.exit(2)


BLEND_OVERWRITE = "an existing .blend (the old one is kept as NAME.blend1, as Blender does)"


def add_overwrite(parser: argparse.ArgumentParser, what: str = "existing outputs") -> None:
    """``--overwrite``: replace ``what`` (without it an existing output is refused)."""
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help=f"replace {what}; without it an existing output is refused",
    )


def add_target(parser: argparse.ArgumentParser) -> None:
    """``--target``: the target rig object (:func:`fpc.api.target_rig`'s default otherwise)."""
    parser.add_argument(
        "--target", help="target rig object (default: fpc_identity == 0 or first rig)"
    )
