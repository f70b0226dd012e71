"""Stream payload layouts shared by every block.

An image stream carries one pixel per transfer in raster order with three marker bits:
``first`` (pixel (0, 0) of a frame), ``eol`` (last pixel of a line) and ``last`` (last pixel of the
frame). Blocks keep their own x/y counters and use the markers to resynchronise (after a reset in
the middle of a frame, a block waits for the next ``first``).
"""

from amaranth.hdl import unsigned
from amaranth.lib import data, stream

__all__ = ["pixel_layout", "pixel_stream", "dog_shape", "dog_layout", "orimag_layout"]


def pixel_layout(shape=unsigned(8)) -> data.StructLayout:
    """Payload of an image stream whose pixels have ``shape``."""
    return data.StructLayout({"data": shape, "first": 1, "eol": 1, "last": 1})


def pixel_stream(shape=unsigned(8)) -> stream.Signature:
    """A ready/valid image stream (``stream.Signature``) of ``pixel_layout(shape)`` payloads."""
    return stream.Signature(pixel_layout(shape))


def dog_shape(cfg):
    """Shape of one DoG value: ``unsigned(dog_bits)`` or ``signed(dog_bits)``."""
    from amaranth.hdl import signed
    return signed(cfg.dog_bits) if cfg.dog_signed else unsigned(cfg.dog_bits)


def dog_layout(cfg) -> data.StructLayout:
    """One DoG->Kp word: the ``dog_count`` (5) DoG values of one octave at one (x, y), plus markers."""
    return pixel_layout(data.ArrayLayout(dog_shape(cfg), cfg.dog_count))


def orimag_layout(cfg) -> data.StructLayout:
    """One OriMag word (the paper's FIFOs A/B/C): magnitude and orientation bin of one pixel."""
    return pixel_layout(data.StructLayout({"mag": unsigned(cfg.mag_bits),
                                           "ori": unsigned((cfg.ori_bins - 1).bit_length())}))
