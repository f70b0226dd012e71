"""The feature record that Kp outputs (the paper's FIFO D) and the software stage consumes."""

import numpy as np

__all__ = ["FEATURE_DTYPE", "DESCRIPTOR_DTYPE", "empty_features", "feature_positions", "sort_descriptors"]

#: One feature. Integer fields are exactly what the RTL emits; ``*_q`` are signed fixed point with
#: ``kp_frac_bits`` (8) fraction bits. Order of a feature list: sorted by (octave, y, x, scale).
FEATURE_DTYPE = np.dtype([
    ("octave", np.int16),     # 0..octaves-1
    ("scale", np.int16),      # DoG index after refinement (1..dog_count-2)
    ("x", np.int16),          # pixel position after refinement, octave pixels
    ("y", np.int16),
    ("off_x", np.int32),      # final sub-pixel offsets of eq. 4, Q.8 (|off| < 0.5 -> |off_q| < 128)
    ("off_y", np.int32),
    ("off_s", np.int32),
    ("contrast", np.int32),   # xi of eq. 5, Q.8 DoG units
    ("moves", np.int16),      # corrections performed (0..max_moves)
])


#: One descriptor of the hardware engine (:mod:`hdl.descriptor`) and of its specification
#: (:func:`golden.descriptor_int.descriptor_records`): the feature, its orientation ``theta`` (16-bit binary
#: angle, a turn = 2**16), its ``rank`` among the feature's orientations (0: the dominant one, then the
#: extra peaks by increasing bin) and the 128 bytes. A feature with several orientations has several records.
DESCRIPTOR_DTYPE = np.dtype(FEATURE_DTYPE.descr + [("theta", np.int32), ("rank", np.int16), ("desc", np.uint8, (128,))])


def sort_descriptors(d: np.ndarray) -> np.ndarray:
    """``d`` in the canonical order: by feature (octave, y, x, scale, offsets, contrast, moves) then ``rank``."""
    keys = [d[k] for k in ("rank", "moves", "contrast", "off_s", "off_y", "off_x", "scale", "x", "y", "octave")]
    return d[np.lexsort(keys)] if len(d) else d


def empty_features(n: int = 0) -> np.ndarray:
    return np.zeros(n, dtype=FEATURE_DTYPE)


def feature_positions(feats: np.ndarray, frac_bits: int = 8):
    """``(x_in, y_in, x_oct, y_oct, scale_f)`` as float arrays: input-image pixels, octave pixels,
    and the fractional DoG scale index."""
    one = float(1 << frac_bits)
    xo = feats["x"] + feats["off_x"] / one
    yo = feats["y"] + feats["off_y"] / one
    f = 2.0 ** feats["octave"].astype(float)
    return xo * f, yo * f, xo, yo, feats["scale"] + feats["off_s"] / one
