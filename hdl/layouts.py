"""Stream payload layouts shared by every block.

An image stream carries one pixel per transfer in raster order with three marker bits:
``first`` (pixel (0, 0) of a frame), ``eol`` (last pixel of a line) and ``last`` (last pixel of the
frame). Blocks keep their own x/y counters and use the markers to resynchronise (after a reset in
the middle of a frame, a block waits for the next ``first``).
"""

from amaranth.hdl import unsigned
from amaranth.lib import data, stream

__all__ = ["pixel_layout", "pixel_stream"]


def pixel_layout(shape=unsigned(8)) -> data.StructLayout:
    """Payload of an image stream whose pixels have ``shape``."""
    return data.StructLayout({"data": shape, "first": 1, "eol": 1, "last": 1})


def pixel_stream(shape=unsigned(8)) -> stream.Signature:
    """A ready/valid image stream (``stream.Signature``) of ``pixel_layout(shape)`` payloads."""
    return stream.Signature(pixel_layout(shape))
