"""Argument types of the ``python -m sim`` command line (one-line errors on bad values)."""

from __future__ import annotations

import argparse


def floats(text: str) -> list[float]:
    """``0.3,0.2`` -> [0.3, 0.2]."""
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None


def engines(text: str) -> list[int]:
    """``1-8``, ``3`` or ``1,4,5``."""
    out: list[int] = []
    try:
        for part in text.split(","):
            a, sep, b = part.partition("-")
            lo, hi = int(a), int(b) if sep else int(a)
            if hi < lo:  # range() would give nothing, and the flag would silently be ignored
                raise argparse.ArgumentTypeError(
                    f"{text!r}: the range {part.strip()} ends below its start")
            out += list(range(lo, hi + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected e.g. 1-8 or 1,4,5") from None
    return out


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 1")
    return v


def words(text: str) -> list[str]:
    """``a, b`` -> ["a", "b"]."""
    return [x.strip() for x in text.split(",") if x.strip()]
