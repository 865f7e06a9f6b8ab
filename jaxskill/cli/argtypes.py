"""Argument types of the ``jaxskill`` parser: numbers checked for finiteness, range and integrality *before* any
cast (``float("nan")`` passes every ``x < 0`` test and ``int(1.7)`` is 1, so neither may be the check), and the
parser class whose errors are one line, ``error: --name: expected ..., got '...'`` with exit code 2.
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = ["Parser", "real", "integer", "SEED_MAX"]

SEED_MAX = 2**63 - 1  # JAX PRNG seeds are 64-bit integers


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (no usage block) and exit code 2; the
    subparsers are made of the same class (argparse passes ``type(self)`` on)."""

    def error(self, message: str):  # type: ignore[override]  # argparse declares NoReturn
        if message.startswith("argument "):
            message = message[len("argument "):]
        print(f"error: {message}".replace("\n", " "), file=sys.stderr)
        sys.exit(2)


def _range_text(lo, hi, lo_open: bool, hi_open: bool) -> str:
    def fmt(v) -> str:
        return str(v) if isinstance(v, int) else f"{v:g}"

    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{fmt(lo)}, {fmt(hi)}{')' if hi_open else ']'}"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {fmt(lo)}"
    if hi is not None:
        return f" {'<' if hi_open else '<='} {fmt(hi)}"
    return ""


def real(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
         unit: str = ""):
    """An argparse ``type=``: a finite float in the range (open or closed ends), else ArgumentTypeError."""
    want = f"a finite number{_range_text(lo, hi, lo_open, hi_open)}{' ' + unit if unit else ''}"

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        # written as "not inside" so that NaN (every comparison False) fails too
        ok = math.isfinite(x) and (lo is None or (x > lo if lo_open else x >= lo)) and (
            hi is None or (x < hi if hi_open else x <= hi))
        if not ok:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return x

    parse.__name__ = "number"
    return parse


def integer(lo: int | None = None, hi: int | None = None):
    """An argparse ``type=``: an integer (``3`` or ``3.0``, not ``2.5``, ``nan`` or ``1e400``) in ``[lo, hi]``."""
    want = f"an integer{_range_text(lo, hi, False, False)}"

    def parse(text: str) -> int:
        try:
            n = int(text.strip())
        except ValueError:
            try:
                x = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
            if not (math.isfinite(x) and x.is_integer() and abs(x) < 2**53):  # exact as a float
                raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
            n = int(x)
        if (lo is not None and n < lo) or (hi is not None and n > hi):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return n

    parse.__name__ = "integer"
    return parse
