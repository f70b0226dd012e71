"""Integer golden descriptor: the bit-exact specification of the software stage in fixed point.

:mod:`golden.descriptor` (float64) stays the reference; this module computes the same algorithm
(dominant orientation, extra orientations, 128-byte descriptor) with integer numpy arithmetic only,
exactly as a hardware descriptor engine would: every value below is an integer, every product is
exact, and rounding happens only where a format says so. Floats appear only (a) when the constant
tables (ROMs) are built, once, and rounded to integers, and (b) at the API boundary, where the
16-bit angle is converted to radians for the float API's return type. Switched in by
``DescriptorParams(arithmetic="int")`` (``siftrtl evaluate --param arithmetic=int``); see
:func:`descriptors`.

Inputs are the hardware's: OriMag's 10-bit magnitude (``mag_bits``, max 594) and 36-bin orientation
code per octave pixel, and Kp's feature record (``x, y`` integer octave pixels, ``off_x, off_y,
off_s`` in Q.``kp_frac_bits`` = Q.8).

Formats (``Q.f`` = f fraction bits; "round" = add half an LSB, then arithmetic shift right, i.e.
round half up; "floor" = plain arithmetic shift). Chosen on the development set only (``siftrtl
evaluate --set-name dev --param arithmetic=int``): every width below can be halved (Q.4 bilinear, Q.6
orientation weight, a 10-bit sin/cos index, a 16-bit mantissa, Q.6 Gaussians, Q.2 magnitudes) without
moving any rate by more than 0.06 point at 0.6, 0.7 or 0.8, so the widths were set by agreement with
the float bytes (tests/test_golden_descriptor_int.py) and by what a datapath naturally has:

* **Region step** ``s`` (octave pixels per grid unit): ROM indexed by the Q.8 scale distance ``d =
  (scale << 8) + off_s - (orimag_scale << 8)`` (clipped to the range a legal feature can have: 1281
  entries at the default), value ``round(2**14 * spacing * 2**(d / (256 intervals)))``, unsigned Q.14
  (15 bits, at most 1.59 * 2**14). A step error of 2**-15 moves the outermost sample (10.6 grid units
  out) by 0.0003 px; a direct ROM avoids an exp2 unit.
* **Angle** ``theta``: 16-bit binary angle (a full turn = 2**16, so it wraps for free and the
  descriptor's relative orientation is one subtraction with its 8 bins in the top 3 bits). The peak is
  first ``t = k * 256 + off`` in Q.8 OriMag bins, converted by the constant multiply ``(t * 58254 +
  2**12) >> 13`` (58254 = round(2**13 * 2**16 / (36 * 256)); error < 0.3 LSB over the turn).
* **OriMag code angles**: ROM ``round(b * 2**16 / 36)``, 36 x 16 bits (the codes are 10-degree bins,
  not a power of two of the turn).
* **sin / cos**: ROM of 2**12 entries per turn (a 1024-entry quarter wave in hardware), signed Q.14,
  indexed by ``theta`` rounded to 12 bits (0.09 degrees: 0.02 px at the outermost sample). Grid
  vectors ``A = round(s cos / 2**14)``, ``B = round(s sin / 2**14)``, signed Q.14. 12 bits rather than
  10: a 10-bit index moves enough samples across pixel boundaries to flip their orientation code, and
  the bytes within 1 level of the float fall from 99.3 % to 97.3 % (coffee, 1002 descriptors).
* **Sample positions**: Q.15 octave pixels, signed 32 bits (at most 2**24). The grid coordinates are
  half-integers ``u, v in {-7.5 .. 7.5}``, so the datapath uses ``U = 2u, V = 2v`` (odd, -15..15):
  ``x = (cx << 7) + A U - B V``, ``y = (cy << 7) + B U + A V`` (``cx, cy`` the Q.8 position); exact.
  Axis-aligned for the orientation histogram: ``x = (cx << 7) + s U``.
* **Bilinear weights**: the position rounded to Q.6 (1/64 px): integer part = top-left pixel, fraction
  ``fx, fy`` in 0..63, weights ``64 - fx`` and ``fx`` (6-bit multipliers; the 1/128 px rounding is far
  below the sampling itself). Outside the image the magnitude is 0 (as the float).
* **Nearest pixel** (the orientation code): the Q.15 position rounded to an integer, clamped to the
  image (edge replication, as the float). From the full position, not the Q.6 one: that second
  rounding flips codes at pixel boundaries (bytes within 1 level of the float: 95.8 % against 99.3 %).
* **Bilinear magnitude**: ``(m00 (64-fx) + m01 fx) (64-fy) + (m10 (64-fx) + m11 fx) fy`` exactly,
  Q.12, 22 bits (the 10-bit magnitude is at most 594). ``mag_interp="nearest"``: ``m << 12``.
* **Gaussian weights**: per-sample ROMs (256 entries) of ``round(256 exp(-(u^2+v^2) / (2 sigma^2)))``,
  unsigned Q.8 (at most 255): ``ori_sigma`` = 4 for the orientation histogram, ``desc_sigma`` = 8 for
  the descriptor (8-bit multiplier; the weights only shape the histograms).
* **Weighted magnitude** ``w = round(m G / 2**16)``: Q.4 magnitude units, 14 bits (at most 9467; the
  product before the shift is 30 bits).
* **Orientation histogram**: 36 bins, sums of ``w`` (22 bits). The two [1, 1, 1] / 3 smoothing passes
  are applied *without* the divisions (a circular [1, 2, 3, 2, 1], 26 bits): the peak, the parabola and
  the 0.8 test are scale-free, so the division is dropped, not rounded.
* **Peak**: the first highest bin ``k``. Parabolic offset ``(r - l) / (2 D)``, ``D = 2 h[k] - l - r >=
  0``, in Q.8 bins (-128..128; 0.04 degrees): ``|off| = floor((256 |r - l| + D) / (2 D))`` (round half
  up), an 8-bit restoring division (:func:`udiv_restoring`); 0 when ``D = 0`` (flat top, as the float).
* **Extra peaks**: strict local maxima with ``hs * 5 >= 4 * max`` (``ori_peaks`` = 0.8 as the exact
  fraction 4/5): constant multiplies, no divider.
* **Relative orientation** of a sample: ``(code_angle[b] - theta) mod 2**16`` rounded to Q.8 of a
  45-degree descriptor bin (0.18 degrees): bin ``o0 = rel >> 8 mod 8``, weights ``256 - fo`` and ``fo``
  (8-bit multiplier). Q.5 rounds small weights of strong edges to 0, which RootSIFT amplifies (bytes
  within 1 level of the float: 98.0 % at Q.5, 99.3 % at Q.8); Q.10 would break the 32-bit lane bound
  below.
* **Spatial weights**: exact. Grid column ``c`` sits at sub-region coordinate ``(2c - 3) / 8``, so the
  float's trilinear weights are multiples of 1/8: in eighths ``(1, 3, 5, 7)`` to the sub-region on one
  side and ``(7, 5, 3, 1)`` to the other (3-bit constants per axis); corners outside the 4 x 4 grid
  are dropped, as in the float.
* **Descriptor histogram**: per bin the exact sum of ``w (256 - fo | fo) wx wy`` in units of Q.4 x
  Q.8 x 1/64, at most :data:`tables`' ``lane_bound`` = 3.87e9 < 2**32 for any 10-bit magnitude (a
  32-bit accumulator per bin; the table build refuses formats that would exceed it).
* **Block floating point**: each descriptor's 128 values are shifted right (floor) by ``e = max(0,
  bitlen(max) - 20)`` (a leading-one detector and a barrel shifter), so that every later width is
  fixed whatever the contrast: 20-bit values (the smallest RootSIFT byte, 1, needs ``v / sum v`` to
  about 1e-6).
* **Norm and clamp**: ``S = sum h^2`` (47 bits), ``n = isqrt(S)`` (24 bits: the exact floor square root
  by the 24-step digit-by-digit method, :func:`isqrt`), ``T = round(n * 13107 / 2**16)`` (``clamp`` = 0.2
  as Q.16), ``c = min(h, T)``. Lowe's first normalisation is folded in: clamping ``h / |h|`` at 0.2 is
  clamping ``h`` at ``0.2 |h|``, with no per-element divide.
* **RootSIFT** (``root``, the default): the second L2 normalisation cancels in the L1 one, so the
  byte is ``round(512 sqrt(c / L1))``, ``L1 = sum c`` (27 bits). One reciprocal per descriptor, ``R =
  floor(2**45 / L1)`` (a 46-step restoring division), then per element ``q = (c R) >> 27`` (``c R <=
  2**45`` since ``c <= L1``; q = 512**2 c / L1 floored, 19 bits) and the byte ``min(255,
  round(sqrt(q)))`` = the number of ``k in 1..255`` with ``q > k (k - 1)`` (a 255-entry threshold ROM
  searched in 8 comparisons, or ``(isqrt(4 q) + 1) >> 1``: :func:`round_sqrt_byte`). ``quant`` must be
  a power of two (512).
* **Plain descriptor** (``root=False``): ``N = isqrt(sum c^2)``, ``R = floor(2**45 / N)``, byte
  ``min(255, ((c R >> 35) + 1) >> 1)`` = ``round(512 c / N)``.

The model evaluates some of this faster than the datapath would, with the same integers (each checked
by a test): the dividers as numpy floor division; the square roots as :func:`isqrt_fast` (the float64
root of the exact input, corrected by one integer step); the byte as a table of
:func:`round_sqrt_byte`; the bilinear on two packed words per pixel (16-bit lanes in a uint32 for
10-bit magnitudes, :class:`_Image`); the sample positions as one float64 matrix product (integers
far below 2**53: exact), or for the orientation's axis-aligned grid as row and column terms whose
indices and fractions are computed once per row and column; the bit lengths as float64 exponents
(below 2**53); and the descriptor histogram summed in another order (integer sums of
non-negative terms: any order gives them, see :func:`histograms`): per OriMag code first, with both y
weights of a sample in the two 32-bit lanes of one int64 (each lane below the lane bound above), then
one float64 matrix product per descriptor with the codes' orientation weights (a ROM indexed by the
relative angle; every product and partial sum an integer below the lane bound < 2**32 < 2**53: exact).

Vectorised over features: per octave and batch (equal batches of at most 128 descriptors, 256 features
for the orientation pass), numpy arrays of shape (n, 256) (the orientation pass (16, 16, n), the
features innermost so that its row and column broadcasts run along contiguous values); the only Python
loops run over octaves, batches and the bits of the dividers / square roots.
"""

from __future__ import annotations

import functools
import math
import sys
from fractions import Fraction

import numpy as np

from .config import SiftConfig
from .descriptor_params import DEFAULT_PARAMS, DescriptorParams
from .features import DESCRIPTOR_DTYPE, sort_descriptors

__all__ = ["STEP_FRAC", "ANGLE_BITS", "TRIG_FRAC", "TRIG_INDEX_BITS", "POS_FRAC", "BIL_FRAC", "GAUSS_FRAC",
           "W_FRAC", "OFF_FRAC", "ORI_FRAC", "HIST_BITS", "RECIP_BITS", "CLAMP_FRAC",
           "isqrt", "isqrt_fast", "udiv", "udiv_restoring", "bit_length", "round_sqrt_byte", "bilinear",
           "angle_to_rad", "tables",
           "dominant_orientation", "orientations", "histograms", "normalise", "describe", "descriptors",
           "descriptor_records"]

STEP_FRAC = 14        #: region step s, unsigned Q.14 octave pixels per grid unit
ANGLE_BITS = 16       #: angles: binary angle, 2**16 per turn
TRIG_FRAC = 14        #: sin / cos ROM, signed Q.14
TRIG_INDEX_BITS = 12  #: sin / cos ROM entries per turn: 2**12
POS_FRAC = 15         #: sample positions, Q.15 octave pixels (half-integer grid doubled)
BIL_FRAC = 6          #: bilinear weights Q.6
GAUSS_FRAC = 8        #: Gaussian weight ROMs, unsigned Q.8
W_FRAC = 4            #: weighted magnitude, Q.4
OFF_FRAC = 8          #: parabolic peak offset, Q.8 OriMag bins
ORI_FRAC = 8          #: descriptor orientation interpolation weight, Q.8 of a 45-degree bin
HIST_BITS = 20        #: mantissa of the block-floating descriptor histogram
RECIP_BITS = 45       #: reciprocal floor(2**45 / L1)
CLAMP_FRAC = 16       #: clamp threshold factor, Q.16
_ORI_CHUNK = 256      #: features per vectorised orientation batch (its (R, R, k) uint32 arrays: 256 kB)
_DESC_CHUNK = 128     #: descriptors per vectorised batch (its (k, R*R) arrays and 5.8 kB accumulator each)


# ---------------------------------------------------------------- arithmetic primitives
def bit_length(x) -> np.ndarray:
    """``int.bit_length`` of each element of a non-negative int64 array (a leading-one detector);
    below ``2**53`` evaluated as the exponent of the exactly represented float64 (``frexp``, 0 for 0),
    else by a binary search over the bits."""
    x = np.asarray(x, dtype=np.int64)
    if x.size == 0 or int(x.max()) < 1 << 53:
        return np.frexp(x.astype(np.float64))[1].astype(np.int64)
    n = np.zeros(x.shape, dtype=np.int64)
    for sh in (32, 16, 8, 4, 2, 1):
        big = (x >> sh) > 0
        n += np.where(big, sh, 0)
        x = np.where(big, x >> sh, x)
    return n + (x > 0)


def isqrt(x, bits: int = 62) -> np.ndarray:
    """Exact ``floor(sqrt(x))`` of each element of a non-negative int64 array below ``2**bits`` (even
    ``bits``): the digit-by-digit (restoring) square root, one result bit per step, ``bits / 2`` steps of
    shift, compare, subtract, as a hardware square-root unit computes it."""
    x = np.array(x, dtype=np.int64, copy=True)
    if np.any(x < 0):
        raise ValueError("isqrt of a negative number")
    bits += bits & 1
    if bits > 62 or np.any(x >> bits):
        raise ValueError(f"isqrt input exceeds {bits} bits")
    res = np.zeros(x.shape, dtype=np.int64)
    bit = np.int64(1) << np.int64(bits - 2)
    while bit > 0:
        t = res + bit
        ge = x >= t
        x = np.where(ge, x - t, x)
        res = np.where(ge, (res >> 1) + bit, res >> 1)
        bit >>= 2
    return res


def isqrt_fast(x, bits: int = 62) -> np.ndarray:
    """:func:`isqrt` (same preconditions, checked) as the model evaluates it: below ``2**52`` the float64
    square root of the exactly represented ``x``, floored and corrected by one integer step either way
    (its error is far below 1), which the tests check equal to the digit-by-digit unit."""
    bits += bits & 1
    if bits > 52:
        return isqrt(x, bits)
    x = np.asarray(x, dtype=np.int64)
    if x.size and x.min() < 0:
        raise ValueError("isqrt of a negative number")
    if x.size and x.max() >> bits:
        raise ValueError(f"isqrt input exceeds {bits} bits")
    r = np.floor(np.sqrt(x.astype(np.float64))).astype(np.int64)
    r -= r * r > x
    r += (r + 1) * (r + 1) <= x
    return r


def udiv_restoring(n, d, qbits: int) -> np.ndarray:
    """The hardware divider: ``floor(n / d)`` of non-negative int64 arrays by a restoring divider of
    ``qbits`` quotient bits. The remainder starts as ``n >> qbits`` (< d), then each step shifts in the
    next bit of ``n``, compares with ``d`` and subtracts (one quotient bit per step; the remainder
    stays below ``2 d``). Requires ``d > 0`` and ``n < d * 2**qbits``."""
    n, d = _udiv_check(n, d, qbits)
    rem = n >> qbits
    q = np.zeros(n.shape, dtype=np.int64)
    for i in range(qbits - 1, -1, -1):
        rem = (rem << 1) | ((n >> i) & 1)
        ge = rem >= d
        rem = np.where(ge, rem - d, rem)
        q |= ge.astype(np.int64) << i
    return q


def udiv(n, d, qbits: int) -> np.ndarray:
    """``floor(n / d)`` as the ``qbits``-bit restoring divider :func:`udiv_restoring` computes it (same
    preconditions, checked); evaluated with numpy's exact integer floor division, which the tests
    check equal to the bit-serial divider."""
    n, d = _udiv_check(n, d, qbits)
    return n // d


def _udiv_check(n, d, qbits):
    n = np.asarray(n, dtype=np.int64)
    d = np.asarray(d, dtype=np.int64)
    if d.shape != n.shape:
        d = np.broadcast_to(d, n.shape)
    if n.size == 0:
        return n, d
    if d.min() <= 0 or n.min() < 0 or d.max() >= (1 << 61):
        raise ValueError("udiv needs n >= 0 and 0 < d < 2**61")
    if qbits > 62 or ((n >> qbits) >= d).any():
        raise ValueError(f"udiv quotient exceeds {qbits} bits")
    return n, d


@functools.lru_cache(maxsize=None)
def _byte_thresholds(top: int = 255) -> np.ndarray:
    k = np.arange(1, top + 1, dtype=np.int64)
    return k * (k - 1)


def round_sqrt_byte(q) -> np.ndarray:
    """``min(255, round(sqrt(q)))`` (round half up) of non-negative int64 ``q``, as uint8: the number of
    ``k in 1..255`` with ``q > k (k - 1)`` (``round(sqrt(q)) >= k`` iff ``q >= (k - 1/2)**2`` iff ``q >
    k^2 - k`` for integer q), a binary search over a 255-entry threshold ROM."""
    return np.take(_byte_table(), np.asarray(q, dtype=np.int64), mode="clip")    # q >= 0: clips above only


@functools.lru_cache(maxsize=None)
def _byte_table() -> np.ndarray:
    """:func:`round_sqrt_byte` of every q in 0..255*254+1 (the model's fast form of the same function:
    the hardware's threshold search or ``(isqrt(4 q) + 1) >> 1``; the tests check all three agree)."""
    th = _byte_thresholds()
    return np.searchsorted(th, np.arange(th[-1] + 2, dtype=np.int64), side="left").astype(np.uint8)


def _round_shift(x, sh: int):
    """``round(x / 2**sh)``, half up (add half an LSB, arithmetic shift)."""
    return (x + (1 << (sh - 1))) >> sh if sh > 0 else x


@functools.lru_cache(maxsize=None)
def _fraction(x: float, max_den: int = 256) -> tuple[int, int]:
    f = Fraction(x).limit_denominator(max_den)
    return f.numerator, f.denominator


def angle_to_rad(theta) -> np.ndarray:
    """Radians in [0, 2 pi) of 16-bit binary angles (the API boundary only)."""
    return np.asarray(theta, dtype=np.int64) * (2.0 * math.pi / (1 << ANGLE_BITS))


# ---------------------------------------------------------------- constant tables (ROMs)
class _Tables:
    pass


@functools.lru_cache(maxsize=64)
def _tables(region, subregions, desc_bins, ori_sigma, desc_sigma, spacing, scale_region, ori_bins,
            intervals, orimag_scale, kp_frac_bits, scales, mag_max):
    t = _Tables()
    one = 1 << kp_frac_bits
    # Region step ROM over every Q.kp_frac_bits scale distance a feature can have (scale 1..dog_count-2,
    # |off_s| < 1).
    dog_count = scales - 1
    lo = (1 - orimag_scale) * one - one
    hi = (max(1, dog_count - 2) - orimag_scale) * one + one
    d = np.arange(lo, hi + 1)
    if scale_region:
        step = spacing * 2.0 ** (d / (one * intervals))
    else:
        step = np.full(d.shape, float(spacing))
    t.step_lo = int(lo)
    t.step = np.round(step * (1 << STEP_FRAC)).astype(np.int64)
    # Largest reach of a sample from the centre (pixels), for the padding of the images.
    t.pad = 3 + int(math.ceil(float(t.step.max()) / (1 << STEP_FRAC) * (region - 1) / 2.0 * math.sqrt(2.0)))
    # Grid: U = 2u, V = 2v (odd integers for an even region), row-major, v outer.
    g2 = 2 * np.arange(region, dtype=np.int64) - (region - 1)
    t.g2 = g2
    t.grid = np.stack([np.ones(region * region), np.tile(g2, region), np.repeat(g2, region)]).astype(np.float64)
    gu = g2 / 2.0
    vv, uu = np.meshgrid(gu, gu, indexing="ij")
    r2 = (uu * uu + vv * vv).ravel()
    gmax = (1 << GAUSS_FRAC) - 1
    t.g_ori = np.minimum(np.round(np.exp(-r2 / (2.0 * ori_sigma ** 2)) * (1 << GAUSS_FRAC)), gmax).astype(np.int32)
    t.g_desc = np.minimum(np.round(np.exp(-r2 / (2.0 * desc_sigma ** 2)) * (1 << GAUSS_FRAC)), gmax).astype(np.int32)
    # sin / cos ROM.
    a = np.arange(1 << TRIG_INDEX_BITS) * (2.0 * math.pi / (1 << TRIG_INDEX_BITS))
    t.cos = np.round(np.cos(a) * (1 << TRIG_FRAC)).astype(np.int64)
    t.sin = np.round(np.sin(a) * (1 << TRIG_FRAC)).astype(np.int64)
    # OriMag code angles.
    t.code_angle = np.round(np.arange(ori_bins) * ((1 << ANGLE_BITS) / ori_bins)).astype(np.int32)
    # Q.8-bins -> binary angle constant multiply.
    t.bins_to_bam_shift = 13
    t.bins_to_bam = int(round((1 << t.bins_to_bam_shift) * (1 << ANGLE_BITS) / (ori_bins * (1 << OFF_FRAC))))
    # Spatial weights along one axis, in units of 1/(2 cell): each grid column gives 2t+1 to the
    # sub-region of its block k and 2 cell - (2t+1) to k - 1. Only the default power-of-two layout.
    cell = region // subregions
    t.cell = cell
    col = np.arange(region)
    blk, tt = (col + cell // 2) // cell, (col + cell // 2) % cell
    t.xw = (2 * tt + 1).astype(np.int32)                   # weight to sub-region blk (if < subregions)
    t.blk = blk
    t.ns, t.nb = subregions, desc_bins
    # Largest value one 32-bit lane of a sub-region's packed accumulator can reach (every magnitude at
    # the 10-bit maximum, all of a sample's orientation weight in that lane): must stay below 2**32.
    wmax = ((mag_max << (2 * BIL_FRAC)) * t.g_desc.astype(np.int64) + (1 << (2 * BIL_FRAC + GAUSS_FRAC - W_FRAC - 1))) \
        >> (2 * BIL_FRAC + GAUSS_FRAC - W_FRAC)
    w1 = np.zeros((subregions, region), dtype=np.int64)
    for r in range(region):
        if blk[r] < subregions:
            w1[blk[r], r] = t.xw[r]
        if blk[r] >= 1:
            w1[blk[r] - 1, r] = 2 * cell - t.xw[r]
    t.wy = w1
    t.lane_bound = int(np.einsum("ir,jc,rc->ij", w1, w1, wmax.reshape(region, region)).max()) << ORI_FRAC
    if t.lane_bound >= 1 << 32:
        raise ValueError(f"descriptor accumulator lane bound {t.lane_bound} exceeds 32 bits")
    return t


def tables(cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS):
    """The constant tables (ROMs) of a configuration: ``step`` (Q.14, indexed by the Q.8 scale distance
    minus ``step_lo``), ``cos`` / ``sin`` (Q.14), ``code_angle`` (16-bit angles of the OriMag codes),
    ``g_ori`` / ``g_desc`` (Q.8 Gaussian weights per grid sample), ``bins_to_bam``."""
    p = params
    _check(p)
    return _tables(p.region, p.subregions, p.desc_bins, float(p.ori_sigma), float(p.desc_sigma), float(p.spacing),
                   bool(p.scale_region), cfg.ori_bins, cfg.intervals, cfg.orimag_scale, cfg.kp_frac_bits, cfg.scales,
                   (1 << cfg.mag_bits) - 1)


def _check(p: DescriptorParams):
    cell = p.region // p.subregions
    if cell & (cell - 1) or p.desc_bins & (p.desc_bins - 1) or p.desc_bins > (1 << 8):
        raise ValueError("the integer descriptor needs power-of-two sub-region sizes and orientation bins")
    q = int(p.quant)
    if q != p.quant or q <= 0 or q & (q - 1):
        raise ValueError(f"the integer descriptor needs a power-of-two quant, got {p.quant}")


# ---------------------------------------------------------------- sampling
def _centres(feats, cfg):
    """Feature centres in Q.POS_FRAC octave pixels and the Q.kp_frac_bits scale distance to OriMag's image."""
    one = 1 << cfg.kp_frac_bits
    cx = (feats["x"].astype(np.int64) << cfg.kp_frac_bits) + feats["off_x"].astype(np.int64)
    cy = (feats["y"].astype(np.int64) << cfg.kp_frac_bits) + feats["off_y"].astype(np.int64)
    d = (feats["scale"].astype(np.int64) - cfg.orimag_scale) * one + feats["off_s"].astype(np.int64)
    sh = POS_FRAC - cfg.kp_frac_bits
    return cx << sh, cy << sh, d


def _step(d, t):
    return t.step[np.clip(d - t.step_lo, 0, len(t.step) - 1)]


class _Image:
    """One octave's OriMag images, padded by ``pad`` (magnitude with zeros, orientation with its edge),
    flattened. For the bilinear sample at top-left pixel ``p`` the model packs the 2 x 2 magnitudes in
    two words of two ``lane``-bit lanes, ``top[p] = (m[p] + m[p+1] << lane) << BIL_FRAC`` and ``dif[p] =
    (m[p+W] + m[p+W+1] << lane) - (m[p] + m[p+1] << lane)``, so that two gathers and a few word
    operations give the two column lerps ``m K + (m' - m) fy`` at once (see :func:`bilinear`, the plain
    formula, which the tests check it against): a model speed-up, the same integers. Each lane's lerp
    lies in ``0 .. max(m) K``, so the packed result is non-negative and below the word size and the
    unsigned (modular) word arithmetic gives it exactly: 16-bit lanes in uint32 when ``max(m) K <
    2**16`` (every 10-bit magnitude: 1023 * 64 < 2**16), else 32-bit lanes in uint64. The orientation
    codes are kept as uint8 (a smaller image to gather from)."""

    def __init__(self, mag, ori, pad):
        mag, ori = np.asarray(mag), np.asarray(ori)
        self.lane = 16 if mag.size == 0 or int(mag.max()) << BIL_FRAC < 1 << 16 else 32
        m = _pad(mag, pad, np.uint32 if self.lane == 16 else np.uint64, edge=False)
        self.mask = (1 << self.lane) - 1
        self.stride = m.shape[1]
        self.mag = m.ravel()
        small = ori.size == 0 or (ori.min() >= 0 and ori.max() < 256)
        self.ori = _pad(ori, pad, np.uint8 if small else np.intp, edge=True).ravel()
        top = np.empty_like(m)                        # m[p] + m[p+1] << lane, then the difference
        np.left_shift(m[:, 1:], self.lane, out=top[:, :-1])     # of the row below, modular:
        top[:, -1] = 0                                # negative lane differences wrap
        top += m
        dif = np.empty_like(top)
        np.subtract(top[1:], top[:-1], out=dif[:-1])
        np.negative(top[-1], out=dif[-1])
        top <<= BIL_FRAC
        self.top, self.dif = top.ravel(), dif.ravel()


def _pad(a, pad: int, dtype, edge: bool):
    """``np.pad(a.astype(dtype), pad)`` (zeros, or ``mode="edge"``), written out: one copy into a
    preallocated array (numpy's general pad is several times slower on these images)."""
    h, w = a.shape
    if h == 0 or w == 0:
        return np.pad(a.astype(dtype), pad, mode="edge" if edge else "constant")
    out = np.zeros((h + 2 * pad, w + 2 * pad), dtype=dtype) if not edge else \
        np.empty((h + 2 * pad, w + 2 * pad), dtype=dtype)
    out[pad:pad + h, pad:pad + w] = a
    if edge:
        out[pad:pad + h, :pad] = a[:, :1]
        out[pad:pad + h, pad + w:] = a[:, -1:]
        out[:pad] = out[pad]
        out[pad + h:] = out[pad + h - 1]
    return out


def _images(orimag, t):
    cache = {}

    def get(o):
        if o not in cache:
            mag, ori = orimag[o]
            cache[o] = _Image(mag, ori, t.pad)
        return cache[o]
    return get


#: Q.POS_FRAC -> Q.BIL_FRAC rounding offset (folded into the centre) and the extra offset that turns it
#: into the nearest-pixel rounding of the full-precision position.
_HALF_BIL = 1 << (POS_FRAC - BIL_FRAC - 1)
_NEAR = (1 << (POS_FRAC - 1)) - _HALF_BIL
_M32 = (1 << 32) - 1
_K = 1 << BIL_FRAC


def bilinear(m00, m01, m10, m11, fx, fy):
    """The bilinear magnitude of the specification, Q.(2 BIL_FRAC): ``(m00 (K - fx) + m01 fx) (K - fy)
    + (m10 (K - fx) + m11 fx) fy``, ``K = 2**BIL_FRAC`` (exact: no rounding)."""
    return (m00 * (_K - fx) + m01 * fx) * (_K - fy) + (m10 * (_K - fx) + m11 * fx) * fy


def _lerp(img: _Image, i00, fx, fy):
    """Bilinear magnitude (:func:`bilinear`, Q.2 BIL_FRAC) from the packed words at top-left index ``i00``
    (fx, fy: Q.BIL_FRAC fractions; broadcastable), in the image's word type."""
    dt = img.top.dtype
    fx, fy = fx.astype(dt, copy=False), fy.astype(dt, copy=False)
    # Two lanes: left column m00 K + (m10 - m00) fy, right column likewise (each < 2**lane, see _Image).
    v = np.take(img.top, i00) + np.take(img.dif, i00) * fy
    return (v & img.mask) * (_K - fx) + (v >> img.lane) * fx


def _sample(img: _Image, xy, p, axis: bool = False):
    """Magnitude (Q.2 BIL_FRAC, exact bilinear, in the image's word type) and orientation code (nearest
    pixel, uint8) at the Q.POS_FRAC positions ``xy`` (int32, x and y stacked on the first axis), which
    already include the image padding and the Q.BIL_FRAC rounding half ``_HALF_BIL``: the descriptor's
    samples ``(2, k, R*R)`` (:func:`_positions`), or with ``axis`` the axis-aligned grid's column and row
    terms ``(2, R, k)`` (:func:`_axis_positions`), whose samples are ``(R, R, k)``: row v, column u,
    feature (pixel indices and fractions are then computed per row and column, not per sample)."""
    def split(a):                                     # x and y parts, broadcastable to the samples
        return (a[0][None], a[1][:, None]) if axis else (a[0], a[1])

    st = img.stride
    nx, ny = split((xy + _NEAR) >> POS_FRAC)
    near = ny * st + nx
    b = np.take(img.ori, near)
    if p.mag_interp == "nearest":
        return np.take(img.mag, near) << (2 * BIL_FRAC), b
    r = xy >> (POS_FRAC - BIL_FRAC)                   # Q.BIL_FRAC, rounded (half folded in)
    f = r & (_K - 1)                                  # 0 .. K - 1: the same bits read as unsigned
    if img.top.itemsize == f.itemsize:
        f = f.view(img.top.dtype)
    ix, iy = split(r >> BIL_FRAC)
    fx, fy = split(f)
    return _lerp(img, iy * st + ix, fx, fy), b


def _positions(cx, cy, A, B, t):
    """Q.POS_FRAC sample positions (int32, (2, k, R*R): x then y, row-major): ``x = cx + A U - B V``, ``y =
    cy + B U + A V`` for the grid's ``U, V`` (the descriptor's rotated grid; the orientation's
    axis-aligned one is :func:`_axis_positions`). Evaluated as one float64 matrix product: exact, every
    product and sum is an integer far below 2**53 (int32 positions)."""
    k = len(cx)
    M = np.empty((2, k, 3))
    M[0, :, 0], M[0, :, 1], M[0, :, 2] = cx, A, -B
    M[1, :, 0], M[1, :, 1], M[1, :, 2] = cy, B, A
    return (M @ t.grid).astype(np.int32)


def _axis_positions(cx, cy, s, t):
    """The axis-aligned grid's positions (:func:`_positions` with ``A = s, B = 0``) as a column term
    ``x`` and a row term ``y`` stacked (int32, (2, R, k); the feature axis innermost, so that every
    broadcast operation of :func:`_sample` runs along k contiguous values)."""
    c = np.stack([cx, cy])[:, None, :]
    return (c + s[None, None, :] * t.g2[None, :, None]).astype(np.int32)


def _per_octave(octave, fn, chunk):
    """``fn(o, rows)`` per octave ``o`` of the features' ``octave`` array, over chunks of at most
    ``chunk`` rows of equal size."""
    for o in np.unique(octave):
        idx = np.flatnonzero(octave == o)
        parts = -(-len(idx) // chunk)
        for part in np.array_split(idx, parts):
            fn(int(o), part)


# ---------------------------------------------------------------- orientation
def _circular(h, margin: int = 1):
    """``h`` (n, nb) with ``margin`` bins of circular margin each side, (n, nb + 2 margin); with one bin,
    ``[:, :-2]`` is every bin's left neighbour and ``[:, 2:]`` its right one (``np.roll`` by 1 and -1
    without its copies). The margin may exceed nb (it wraps round as often as needed)."""
    n, nb = h.shape
    e = np.empty((n, nb + 2 * margin), dtype=h.dtype)
    e[:, margin:margin + nb] = h
    for j in range(margin):
        e[:, j] = h[:, (j - margin) % nb]
        e[:, margin + nb + j] = h[:, j % nb]
    return e


def _smooth(hist, passes):
    """``passes`` circular [1, 1, 1] passes without the division (x 3**passes): the histogram with
    ``passes`` bins of circular margin each side, each pass a three-term sum one bin narrower each side."""
    if passes <= 0:
        return hist
    e = _circular(hist, passes)
    for _ in range(passes):
        hs = e[:, :-2] + e[:, 1:-1]
        hs += e[:, 2:]
        e = hs
    return e


def _peak_theta(hs, rows, k, t):
    """16-bit angle of the parabola through bins k-1, k, k+1 of rows ``rows`` of ``hs``."""
    nb = hs.shape[1]
    left, mid, right = hs[rows, (k - 1) % nb], hs[rows, k], hs[rows, (k + 1) % nb]
    D = 2 * mid - left - right
    N = right - left
    ok = D > 0
    Dd = np.where(ok, D, 1)
    mag = udiv(np.where(ok, (np.abs(N) << OFF_FRAC) + Dd, 0), 2 * Dd, OFF_FRAC)
    off = np.where(N < 0, -mag, mag)
    tq = (k.astype(np.int64) << OFF_FRAC) + off
    sh = t.bins_to_bam_shift
    return ((tq * t.bins_to_bam + (1 << (sh - 1))) >> sh) & ((1 << ANGLE_BITS) - 1)


def _histograms(orimag, feats, cfg, p, t, images):
    n, nb = len(feats), cfg.ori_bins
    hist = np.zeros((n, nb), dtype=np.int64)
    cx, cy, d = _centres(feats, cfg)
    s = _step(d, t)
    off = (t.pad << POS_FRAC) + _HALF_BIL
    cx, cy = cx + off, cy + off
    sh = 2 * BIL_FRAC + GAUSS_FRAC - W_FRAC
    g = t.g_ori.astype(np.uint32).reshape(p.region, p.region, 1)      # the product m g is below 2**30

    def fill(o, idx):
        img = images(o)
        k = len(idx)
        m, b = _sample(img, _axis_positions(cx[idx], cy[idx], s[idx], t), p, axis=True)     # (R, R, k)
        w = (m * g + (1 << (sh - 1))) >> sh                          # the image's word type
        flat = b + np.arange(k, dtype=np.intp) * nb
        h = np.zeros(k * nb, dtype=w.dtype)       # uint32 for 10-bit magnitudes: 256 samples of 14 bits
        np.add.at(h, flat.ravel(), w.ravel())
        hist[idx] = h.reshape(k, nb)

    _per_octave(feats["octave"], fill, _ORI_CHUNK)
    return hist


def _orientation_histograms(orimag, feats, cfg, p, images):
    """``(t, hist, hs, top)``: the tables, the raw 36-bin histograms, their smoothed form and each one's
    highest bin."""
    t = tables(cfg, p)
    hist = _histograms(orimag, feats, cfg, p, t, images or _images(orimag, t))
    hs = _smooth(hist, p.ori_smooth)
    return t, hist, hs, np.argmax(hs, axis=1)


def dominant_orientation(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS, _images_=None):
    """``(theta, hist)``: the dominant orientation of each feature as a 16-bit binary angle (int64,
    0..65535) and the raw integer 36-bin histograms (int64, Q.4 magnitude units)."""
    feats = np.asarray(feats)
    n = len(feats)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, cfg.ori_bins), dtype=np.int64)
    t, hist, hs, top = _orientation_histograms(orimag, feats, cfg, params, _images_)
    return _peak_theta(hs, np.arange(n), top, t), hist


def orientations(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS, _images_=None):
    """``(index, theta)`` (16-bit angles): the dominant peak of each feature, then every other strict
    local peak of the smoothed histogram with ``hs >= ori_peaks * max`` (as the exact fraction
    ``num / den`` of :func:`_fraction`: ``hs * den >= num * max``), as :func:`golden.descriptor.orientations`."""
    feats = np.asarray(feats)
    n = len(feats)
    if n == 0:
        return np.arange(0), np.zeros(0, dtype=np.int64)
    t, _, hs, top = _orientation_histograms(orimag, feats, cfg, params, _images_)
    rows, ks = np.arange(n), top
    if params.ori_peaks > 0:
        num, den = _fraction(params.ori_peaks)
        e = _circular(hs)
        peak = (hs > e[:, :-2]) & (hs > e[:, 2:]) & (hs * den >= num * hs[rows, top][:, None])
        peak[rows, top] = False
        r, k = np.divmod(np.flatnonzero(peak), hs.shape[1])           # row-major, as np.nonzero
        rows, ks = np.concatenate([rows, r]), np.concatenate([top, k])
    return rows, _peak_theta(hs, rows, ks, t)


# ---------------------------------------------------------------- descriptor
def normalise(h, p: DescriptorParams = DEFAULT_PARAMS):
    """The bytes (uint8, (n, 128)) of raw integer histograms ``h`` (int64, (n, 128)): block floating
    point, clamp, RootSIFT (or plain L2 with ``root=False``) as the module docstring says."""
    e = np.maximum(bit_length(h.max(axis=1)) - HIST_BITS, 0)
    h = h >> e[:, None]
    S = np.einsum("ij,ij->i", h, h)
    nrm = isqrt_fast(S, 2 * HIST_BITS + 8)
    cq = int(round(p.clamp * (1 << CLAMP_FRAC)))
    T = _round_shift(nrm * cq, CLAMP_FRAC)
    c = np.minimum(h, T[:, None])
    qb = int(p.quant).bit_length() - 1
    if p.root:
        L1 = c.sum(axis=1)
        ok = L1 > 0
        R = np.where(ok, udiv(np.where(ok, 1 << RECIP_BITS, 0), np.where(ok, L1, 1), RECIP_BITS + 1), 0)
        q = (c * R[:, None]) >> (RECIP_BITS - 2 * qb)
        return round_sqrt_byte(q)
    N = isqrt_fast(np.einsum("ij,ij->i", c, c), 2 * HIST_BITS + 8)
    ok = N > 0
    R = np.where(ok, udiv(np.where(ok, 1 << RECIP_BITS, 0), np.where(ok, N, 1), RECIP_BITS + 1), 0)
    v = (((c * R[:, None]) >> (RECIP_BITS - qb - 1)) + 1) >> 1
    return np.minimum(v, 255).astype(np.uint8)


def _relative_orientation(theta, t):
    """``rel`` (int64, (n, codes)): each OriMag code's angle relative to the descriptor's ``theta`` in
    Q.ORI_FRAC descriptor bins, 0 .. nb << ORI_FRAC (bin ``o0 = rel >> ORI_FRAC mod nb``, weight ``fo =
    rel mod 2**ORI_FRAC`` to ``o0 + 1``)."""
    osh = ANGLE_BITS - (t.nb.bit_length() - 1) - ORI_FRAC
    rel = t.code_angle[None, :] - theta.astype(np.int32)[:, None]      # int32: 16-bit angles
    rel &= (1 << ANGLE_BITS) - 1
    return _round_shift(rel, osh)


@functools.lru_cache(maxsize=None)
def _orientation_weight_rom(nb: int) -> np.ndarray:
    """Row ``rel`` (0 .. nb << ORI_FRAC): the orientation weights of a sample at ``rel`` in the ``nb``
    descriptor bins, ``2**ORI_FRAC - fo`` to ``o0`` and ``fo`` to ``o0 + 1`` (float64, small integers)."""
    rel = np.arange((nb << ORI_FRAC) + 1)
    o0, fo = (rel >> ORI_FRAC) & (nb - 1), rel & ((1 << ORI_FRAC) - 1)
    W = np.zeros((len(rel), nb))
    W[rel, o0] = (1 << ORI_FRAC) - fo
    W[rel, (o0 + 1) & (nb - 1)] += fo
    return W


#: Which uint32 half of an int64 is its low 32-bit lane (the byte order of this machine).
_LO = 0 if sys.byteorder == "little" else 1


def histograms(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS, theta=None,
               _images_=None, _rows_=None):
    """``(theta, raw)``: 16-bit angles (int64) and the raw integer descriptor histograms (int64, (n, 128),
    units Q.W_FRAC x Q.ORI_FRAC x 1/8 x 1/8, row-major over sub-regions then orientation) of ``feats``;
    ``theta`` (16-bit angles, one per feature) skips the orientation histogram. ``_rows_``: describe
    ``feats[_rows_]`` (indexes the few fields used, not the whole records).

    Evaluated in an order the datapath does not use, with the same integers (all sums of non-negative
    integers, so any order gives them): per descriptor, first ``H[y, x, b]``, the spatially weighted
    sum of ``w`` over the samples of OriMag code ``b`` in sub-region (y, x), then ``raw[y, x, o] = sum_b
    H[y, x, b] W[b, o]`` with ``W`` the code's two orientation weights (:func:`_orientation_weight_rom`,
    which depend only on the descriptor and the code). ``H`` is gathered with the two y weights of a
    sample in the two 32-bit lanes of one int64 (lane 0 to the sub-region of the row's block, lane 1
    to the one before; each lane is at most the sub-region's total, < ``t.lane_bound`` / 2**ORI_FRAC,
    so no carry crosses lanes), one scatter-add per sample and x side: both sides share one index
    array, the left side's word being the right side's less one sub-region (``nc`` words), summed
    into the accumulator seen ``nc`` words apart (a side outside the grid has weight 0 and leaves the
    word it names, in a neighbouring block or a margin, unchanged). The product with ``W`` is a
    float64 matrix product: exact, since every product and partial sum is a non-negative integer at
    most the bin's final value, < ``t.lane_bound`` < 2**32 < 2**53."""
    p = params
    feats = np.asarray(feats)
    if _rows_ is not None and theta is None:
        feats, _rows_ = feats[_rows_], None
    n = len(feats) if _rows_ is None else len(_rows_)
    t = tables(cfg, p)
    ns, nbins, nc = t.ns, t.nb, t.code_angle.size
    nd = ns * ns * nbins
    images = _images_ or _images(orimag, t)
    if theta is None:
        theta, _ = dominant_orientation(orimag, feats, cfg, p, images)
    theta = np.asarray(theta, dtype=np.int64).reshape(n) & ((1 << ANGLE_BITS) - 1)
    if n == 0:
        return theta, np.zeros((0, nd), dtype=np.int64)
    cx, cy, d = _centres(feats, cfg)
    octave = feats["octave"]
    if _rows_ is not None:
        cx, cy, d, octave = cx[_rows_], cy[_rows_], d[_rows_], octave[_rows_]
    off = (t.pad << POS_FRAC) + _HALF_BIL
    cx, cy = cx + off, cy + off
    s = _step(d, t)
    ti = _round_shift(theta, ANGLE_BITS - TRIG_INDEX_BITS) & ((1 << TRIG_INDEX_BITS) - 1)
    A = _round_shift(s * t.cos[ti], TRIG_FRAC)
    B = _round_shift(s * t.sin[ti], TRIG_FRAC)
    rel = _relative_orientation(theta, t)
    sh = 2 * BIL_FRAC + GAUSS_FRAC - W_FRAC
    g = t.g_desc.astype(np.uint32)                                    # the product m g is below 2**30
    cell = t.cell
    # Grid row / column j gives t.xw[j] (in units of 1/(2 cell)) to the sub-region of its block blk[j]
    # and 2 cell - t.xw[j] to blk[j] - 1. In y both go in the two 32-bit lanes of one word (a side
    # outside the 4 x 4 grid falls in a dropped lane: lane 0 of block ns, lane 1 of block 0). In x the
    # left side's word is the right side's minus one sub-region (nc words): one index array, two
    # scatters into the accumulator offset by nc; a side outside the grid has weight 0, so the word it
    # names (a neighbouring block's, or the nc-word margins at either end) is left unchanged.
    blk, xw = t.blk, t.xw.astype(np.int64)
    wy = xw + ((2 * cell - xw) << 32)                                     # per row, both lanes
    wr, wl = np.where(blk < ns, xw, 0), np.where(blk >= 1, 2 * cell - xw, 0)
    Pr, Pl = (wy[:, None] * wr[None, :]).ravel(), (wy[:, None] * wl[None, :]).ravel()
    # Accumulator layout per descriptor: (row block 0..ns, x sub-region, code); index per sample.
    nacc = (ns + 1) * ns * nc
    C = ((blk[:, None] * ns + blk[None, :]) * nc).ravel().astype(np.intp)   # the right side's word
    kmax = min(n, _DESC_CHUNK)                                            # the largest batch
    C = C[None] + (np.arange(kmax, dtype=np.intp) * nacc)[:, None]
    W = _orientation_weight_rom(nbins)
    raw = np.zeros((n, nd), dtype=np.int64)
    buf = np.empty(kmax * nacc + 2 * nc, dtype=np.int64)

    def fill(o, idx):
        img = images(o)
        k = len(idx)
        m, b = _sample(img, _positions(cx[idx], cy[idx], A[idx], B[idx], t), p)
        w = (m * g + (1 << (sh - 1))) >> sh                                   # Q.W_FRAC
        if w.dtype != np.uint32:                                              # uint32 x int64 is int64
            w = w.astype(np.int64)
        margin = buf[:k * nacc + 2 * nc]
        margin.fill(0)
        acc = margin[nc:nc + k * nacc]
        ix = (b + C[:k]).ravel()
        np.add.at(margin[nc:], ix, (w * Pr).ravel())                      # right side: word ix
        np.add.at(margin, ix, (w * Pl).ravel())                           # left side: word ix - nc
        # Unpack (the lanes are the two uint32 halves): H[y] = lane 0 of block y + lane 1 of block y + 1.
        a = acc.view(np.uint32).reshape(k, ns + 1, ns * nc, 2)
        H = (a[:, :ns, :, _LO] + a[:, 1:, :, 1 - _LO]).astype(np.float64)
        raw[idx] = np.matmul(H.reshape(k, ns * ns, nc), np.take(W, rel[idx], axis=0)).reshape(k, nd)

    _per_octave(octave, fill, _DESC_CHUNK)
    return theta, raw


def describe(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS, theta=None, _images_=None,
             _rows_=None):
    """``(theta, desc)``: 16-bit angles (int64) and the 128-byte descriptors (uint8) of ``feats`` (of
    ``feats[_rows_]`` if given); ``theta`` (16-bit angles, one per feature) skips the orientation histogram."""
    theta, raw = histograms(orimag, feats, cfg, params, theta, _images_, _rows_)
    return theta, normalise(raw, params)


def descriptors(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS):
    """``(index, angles_rad, desc)`` as :func:`golden.descriptor.descriptors`: the integer pipeline; the
    angles (16-bit binary angles inside) are converted to float radians for the common API."""
    t = tables(cfg, params)
    images = _images(orimag, t)
    idx, theta = orientations(orimag, feats, cfg, params, images)
    _, desc = describe(orimag, feats, cfg, params, theta=theta, _images_=images, _rows_=idx)
    return idx, angle_to_rad(theta), desc


def descriptor_records(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS) -> np.ndarray:
    """What the hardware engine emits for ``feats``: one :data:`golden.features.DESCRIPTOR_DTYPE` record per
    orientation (the feature's fields, the 16-bit ``theta``, the 128 bytes), in
    :func:`golden.features.sort_descriptors` order. Only 128-byte layouts (4 x 4 x 8)."""
    feats = np.asarray(feats)
    t = tables(cfg, params)
    images = _images(orimag, t)
    idx, theta = orientations(orimag, feats, cfg, params, images)
    _, desc = describe(orimag, feats, cfg, params, theta=theta, _images_=images, _rows_=idx)
    out = np.zeros(len(idx), DESCRIPTOR_DTYPE)
    for k in feats.dtype.names:
        out[k] = feats[k][idx]
    out["theta"] = theta
    out["desc"] = desc
    # rank: 0 for the first n (the dominant peaks), then 1, 2, ... along each feature's extra peaks
    rank = np.zeros(len(idx), np.int16)
    extra = idx[len(feats):]
    if len(extra):
        starts = np.r_[0, np.flatnonzero(np.diff(extra)) + 1]
        pos = np.arange(len(extra)) - np.repeat(starts, np.diff(np.r_[starts, len(extra)]))
        rank[len(feats):] = pos + 1
    out["rank"] = rank
    return sort_descriptors(out)
