"""Image frames as pixel-stream payloads and back (raster order, ``first``/``eol``/``last`` markers).

The stimulus of every image-stream test and of the system driver (:mod:`sim.system`): ``frame_payloads``
(dicts, for pysim benches), ``frame_packed`` (one uint64 array, the fast form for full frames) and
``payloads_to_image`` (collected payloads back to an array, checking the markers).
"""

from __future__ import annotations

import numpy as np

from hdl.layouts import pixel_layout

from .backends.plan import pack_fields

__all__ = ["frame_payloads", "frame_packed", "payloads_to_image"]


def frame_payloads(img: np.ndarray) -> list[dict]:
    """Raster-order pixel payloads (``data``, ``first``, ``eol``, ``last``) of one 2-D frame."""
    h, w = img.shape
    out = []
    for y in range(h):
        for x in range(w):
            out.append({"data": int(img[y, x]), "first": int(x == 0 and y == 0), "eol": int(x == w - 1),
                        "last": int(x == w - 1 and y == h - 1)})
    return out


def frame_packed(img: np.ndarray, shape=None) -> np.ndarray:
    """``frame_payloads`` packed for ``pixel_layout(shape)`` as a uint64 array, without a Python loop
    (the fast input form of ``sim.backends.simulate`` for full frames)."""
    h, w = img.shape
    x, y = np.meshgrid(np.arange(w), np.arange(h))
    layout = pixel_layout() if shape is None else pixel_layout(shape)
    return pack_fields(layout, data=img.ravel(), first=((x == 0) & (y == 0)).ravel(), eol=(x == w - 1).ravel(),
                       last=((x == w - 1) & (y == h - 1)).ravel())


def payloads_to_image(payloads, w: int, h: int, field: str = "data", signed_bits: int | None = None):
    """Rebuild an (h, w) int array from collected payload dicts, checking the marker bits."""
    if len(payloads) != w * h:
        raise AssertionError(f"expected {w * h} pixels, got {len(payloads)}")
    vals = np.array([p[field] for p in payloads], dtype=np.int64).reshape(h, w)
    if signed_bits:
        vals = np.where(vals >= 1 << (signed_bits - 1), vals - (1 << signed_bits), vals)
    for i, p in enumerate(payloads):
        x, y = i % w, i // w
        exp = (int(x == 0 and y == 0), int(x == w - 1), int(x == w - 1 and y == h - 1))
        got = (p.get("first", exp[0]), p.get("eol", exp[1]), p.get("last", exp[2]))
        if tuple(int(v) for v in got) != exp:
            raise AssertionError(f"marker bits wrong at pixel ({x}, {y}): {got} != {exp}")
    return vals
