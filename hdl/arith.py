"""Arithmetic that the FPGA's DSP blocks should not be spent on.

:func:`const_mul` multiplies by a constant with shifts and adders: the constant's canonical signed-digit
form (no two adjacent non-zero digits, so at most ``ceil((n + 1) / 2)`` terms for ``n`` bits) summed as
a balanced tree. The result is exactly ``value * c``; a synthesiser would otherwise map a product wider
than a few bits onto a hardware multiplier, and the DoG block's 36 filters alone would use more of them
than an ECP5-85 has (156).
"""

from __future__ import annotations

from amaranth.hdl import Const, Value

__all__ = ["csd_digits", "const_mul"]


def csd_digits(c: int) -> list[tuple[int, int]]:
    """``[(shift, +1 or -1), ...]`` with ``sum(d << s) == c`` (``c >= 0``) and no two adjacent shifts."""
    if c < 0:
        raise ValueError(f"const_mul takes a constant >= 0, got {c}")
    digits, s = [], 0
    while c:
        if c & 1:
            d = 2 - (c & 3)          # +1 when c = ...01, -1 when c = ...11
            digits.append((s, d))
            c -= d
        c >>= 1
        s += 1
    return digits


def _tree(terms):
    while len(terms) > 1:
        terms = [terms[i] + terms[i + 1] if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def const_mul(value, c: int) -> Value:
    """``value * c`` (``value`` signed or unsigned, ``c`` a constant >= 0) as shifts and adds; assign it to
    a signal wide enough for the product (the expression may carry a sign bit of its own)."""
    value = Value.cast(value)
    digits = csd_digits(c)
    if not digits:
        return Const(0, 1)
    pos = [value << s for s, d in digits if d > 0]
    neg = [value << s for s, d in digits if d < 0]
    total = _tree(pos)
    return total - _tree(neg) if neg else total
