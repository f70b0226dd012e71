"""Software stage: dominant orientation and 128-byte descriptor (III-C, IV-C4; the paper's NIOS II).

The inputs are exactly what the hardware hands to the processor: per octave the 10-bit magnitude
and the 36-bin orientation images of OriMag (FIFOs A/B/C, configuration 12 of Fig. 2: one Gaussian
image per octave, ``cfg.orimag_scale``) and the feature records of Kp (FIFO D). Everything is
vectorised over features; the only Python loops run over the octaves (one OriMag image each) and
the 8 corners of the trilinear interpolation.

Choices where the paper is silent (also in docs/design.md "Software descriptor and matching"):

* **Region.** A 16x16 grid of samples centred on the feature's sub-pixel position in octave pixels:
  grid coordinates ``u, v in {-7.5, ..., 7.5}``, always read from the one OriMag image of the
  feature's octave (configuration 12 of Fig. 2). By default (``scale_region=True``) the grid step is
  ``sigma(scale_f) / sigma(orimag_scale) = 2**((scale_f - orimag_scale) / intervals)`` octave pixels
  (0.63 to 1.59 for scales 1-3 with offsets), the ratio of the feature's blur to the blur of the
  image OriMag used, so the region covers the same scene area whatever the scale. ``scale_region=
  False`` is the paper's literal fixed 16x16-pixel region. Measured on the 35 pairs of
  :mod:`sim.experiments.evaluate` (``siftrtl evaluate --param scale_region=0``): the fixed region has more
  matches, all of them on the rotations, at a lower rate (97.2 % against 97.6 % at ratio 0.6), and it
  is not scale invariant: the 0.7x scale pairs fall from 279 to 35 correct matches. ``spacing``
  multiplies the step (1 by default; 1.25-2.5 measured no better).
* **Sampling.** Orientation is always taken at the nearest pixel (a 36-bin code cannot be
  interpolated); magnitude is bilinear (``mag_interp="bilinear"``, the default) or nearest.
* **Border.** Samples that fall outside the octave image carry zero weight (OriMag's magnitude is
  already 0 on the outermost ring, so this equals clamping). Every feature gets a descriptor; none
  are dropped.
* **Dominant orientation.** Histogram of 36 bins (OriMag's own bins, 10 degrees, bin b centred at
  b*10 degrees) over the unrotated 16x16 region, each sample weighted by its magnitude times a
  Gaussian of its distance from the feature, sigma ``ori_sigma`` = 4 grid units (2, 3, 6 measured
  within a point). The histogram is circularly smoothed ``ori_smooth`` = 2 times with [1, 1, 1] / 3
  (Lowe smooths it too; it makes the peak robust to the coarse 10-degree / 5-iteration CORDIC codes).
  "Interpolation among the three highest peaks" is read as Lowe's parabola through the highest bin and
  its two neighbours: offset ``0.5 (h[k-1] - h[k+1]) / (h[k-1] - 2 h[k] + h[k+1])`` bins. The paper
  keeps only the dominant orientation; by default (``ori_peaks`` = 0.8) every other peak of at least 0.8 of
  the highest gives the feature one more descriptor (Lowe's extra orientations; ``ori_peaks=0``: one).
* **Descriptor.** The grid is rotated by the dominant orientation theta (image axes, x right, y
  down, the convention of eq. 8): sample (u, v) is read at ``c + s R(theta) (u, v)``. Each sample's
  orientation relative to theta goes into 8 bins of 45 degrees; spatial position into 4x4
  sub-regions of 4x4 samples. Weights: magnitude x Gaussian window of sigma ``desc_sigma`` (8 =
  half the region, Lowe) x trilinear interpolation over (row, column, orientation) bins. The 128
  values (row-major over sub-regions, then orientation) are normalised to unit length, clamped at
  ``clamp`` = 0.2 and renormalised (Lowe), then, with ``root`` (the default), L1-normalised and
  square-rooted (RootSIFT, Arandjelovic & Zisserman 2012: Euclidean distance between such vectors
  is the Hellinger distance between the histograms), and quantised as ``min(255, round(512 v))``.
  Measured on the 35 pairs of :mod:`sim.experiments.evaluate` (``siftrtl evaluate --param root=0``): RootSIFT
  raises the correct-match rate from 96.3 % to 97.6 % at ratio 0.6 and from 82.2 % to 88.1 % at
  0.8, with more correct matches at both; the hardware's coarse gradients (36 orientation codes,
  10-bit magnitudes of 8-bit Gaussians) let a few strong edges dominate a plain descriptor. A lower
  clamp trades correct matches for rate (``siftrtl evaluate --param clamp=0.1``).
"""

from __future__ import annotations

import math

import numpy as np

from .config import SiftConfig
from .descriptor_int import descriptors as int_descriptors
from .descriptor_params import DEFAULT_PARAMS, DESCRIPTOR_PRESETS, DescriptorParams
from .features import feature_positions

__all__ = ["DescriptorParams", "DEFAULT_PARAMS", "DESCRIPTOR_PRESETS", "dominant_orientation", "describe",
           "orientations", "descriptors"]




def _grid(p: DescriptorParams):
    """Grid coordinates (u, v) of the region's samples, each of shape (R*R,), row-major (v outer)."""
    g = np.arange(p.region, dtype=np.float64) - (p.region - 1) / 2.0
    v, u = np.meshgrid(g, g, indexing="ij")
    return u.ravel(), v.ravel()


def _region_scale(feats, cfg: SiftConfig, p: DescriptorParams) -> np.ndarray:
    if not p.scale_region:
        return np.full(len(feats), float(p.spacing))
    scale_f = feature_positions(feats, cfg.kp_frac_bits)[4]
    return p.spacing * 2.0 ** ((scale_f - cfg.orimag_scale) / cfg.intervals)


def _sample(mag, ori, cx, cy, theta, s, p: DescriptorParams):
    """Sample one octave's images on the (rotated, scaled) grid of each feature.

    Returns ``(m, b)`` of shape (n, R*R): magnitude (float, 0 outside the image) and orientation bin
    (int, nearest pixel, clamped to the image). The images are padded once (magnitude with zeros,
    orientation with its edge) so that no sample needs a bounds test."""
    h, w = mag.shape
    u, v = _grid(p)
    c, sn = np.cos(theta)[:, None], np.sin(theta)[:, None]
    s = s[:, None]
    px = cx[:, None] + s * (c * u - sn * v)
    py = cy[:, None] + s * (sn * u + c * v)
    if px.size == 0:
        return np.zeros(px.shape), np.zeros(px.shape, dtype=np.int64)
    pad = 2 + max(0, int(math.ceil(max(-px.min(), -py.min(), px.max() - (w - 1), py.max() - (h - 1)))))
    stride = w + 2 * pad
    magp = np.pad(mag.astype(np.float64), pad).ravel()
    orip = np.pad(ori, pad, mode="edge").ravel()
    near = (np.floor(py + 0.5).astype(np.int64) + pad) * stride + np.floor(px + 0.5).astype(np.int64) + pad
    b = orip[near]
    if p.mag_interp == "nearest":
        return magp[near], b
    x0 = np.floor(px)
    y0 = np.floor(py)
    fx, fy = px - x0, py - y0
    i00 = (y0.astype(np.int64) + pad) * stride + x0.astype(np.int64) + pad
    gx, gy = 1.0 - fx, 1.0 - fy
    m = magp[i00] * gx * gy
    m += magp[i00 + 1] * fx * gy
    m += magp[i00 + stride] * gx * fy
    m += magp[i00 + stride + 1] * fx * fy
    return m, b


def _per_octave(orimag, feats, cfg, fn):
    """Run ``fn(mag, ori, index_array)`` for each octave's features (features of one octave share an
    image, so this is the only loop: over at most ``cfg.octaves`` octaves)."""
    for o in np.unique(feats["octave"]):
        idx = np.flatnonzero(feats["octave"] == o)
        mag, ori = orimag[int(o)]
        fn(np.asarray(mag), np.asarray(ori), idx)


def dominant_orientation(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS):
    """Dominant orientation (radians in [0, 2 pi), image axes) of each feature, and the histograms.

    ``orimag`` is the list of per-octave ``(mag, bin)`` images of :func:`golden.orimag.orimag_pyramid`."""
    p = params
    feats = np.asarray(feats)
    n, nb = len(feats), cfg.ori_bins
    hist = np.zeros((n, nb))
    if n == 0:
        return np.zeros(0), hist
    _, _, xo, yo, _ = feature_positions(feats, cfg.kp_frac_bits)
    sc = _region_scale(feats, cfg, p)
    u, v = _grid(p)
    gw = np.exp(-(u * u + v * v) / (2.0 * p.ori_sigma ** 2))

    def fill(mag, ori, idx):
        m, b = _sample(mag, ori, xo[idx], yo[idx], np.zeros(len(idx)), sc[idx], p)
        wts = m * gw[None, :]
        flat = (np.arange(len(idx))[:, None] * nb + b).ravel()
        hist[idx] = np.bincount(flat, weights=wts.ravel(), minlength=len(idx) * nb).reshape(len(idx), nb)

    _per_octave(orimag, feats, cfg, fill)
    hs = hist.copy()
    for _ in range(p.ori_smooth):
        hs = (np.roll(hs, 1, axis=1) + hs + np.roll(hs, -1, axis=1)) / 3.0
    k = np.argmax(hs, axis=1)
    theta = _peak_angle(hs, np.arange(n), k, nb)
    return theta, hist


def _peak_angle(hs, rows, k, nb):
    """Parabolic interpolation of histogram rows ``rows`` around bin ``k``, radians."""
    left, mid, right = hs[rows, (k - 1) % nb], hs[rows, k], hs[rows, (k + 1) % nb]
    den = left - 2.0 * mid + right
    # den < 0 at a strict peak; a flat top (den == 0) keeps the bin centre.
    off = np.where(den < 0, 0.5 * (left - right) / np.where(den < 0, den, -1.0), 0.0)
    return ((k + off) * (2.0 * math.pi / nb)) % (2.0 * math.pi)


def orientations(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS):
    """``(index, theta)``: one row per descriptor to compute. With ``params.ori_peaks == 0`` exactly
    :func:`dominant_orientation` (index = 0..n-1); otherwise the dominant peak of each feature, then
    (appended, in feature order) every other strict local peak of the smoothed histogram reaching
    ``ori_peaks`` times the highest."""
    theta, hist = dominant_orientation(orimag, feats, cfg, params)
    n = len(theta)
    if params.ori_peaks <= 0 or n == 0:
        return np.arange(n), theta
    nb = hist.shape[1]
    hs = hist.copy()
    for _ in range(params.ori_smooth):
        hs = (np.roll(hs, 1, axis=1) + hs + np.roll(hs, -1, axis=1)) / 3.0
    top = np.argmax(hs, axis=1)
    peak = (hs > np.roll(hs, 1, axis=1)) & (hs > np.roll(hs, -1, axis=1)) \
        & (hs >= params.ori_peaks * hs.max(axis=1, keepdims=True))
    peak[np.arange(n), top] = False
    r, k = np.nonzero(peak)
    return np.r_[np.arange(n), r], np.r_[theta, _peak_angle(hs, r, k, nb)]


def describe(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS, angles=None):
    """``(angles_rad, desc)``: dominant orientation of each feature (float64, [0, 2 pi)) and its
    128-byte descriptor (uint8, shape (n, 128)), in the order of ``feats``. ``angles`` (radians, one
    per feature) skips the orientation histogram and describes at the given orientations."""
    p = params
    feats = np.asarray(feats)
    n = len(feats)
    ns, nb, nd = p.subregions, p.desc_bins, p.subregions * p.subregions * p.desc_bins
    if angles is None:
        theta, _ = dominant_orientation(orimag, feats, cfg, p)
    else:
        theta = np.asarray(angles, dtype=np.float64).reshape(n) % (2.0 * math.pi)
    if n == 0:
        return theta, np.zeros((0, nd), dtype=np.uint8)
    _, _, xo, yo, _ = feature_positions(feats, cfg.kp_frac_bits)
    sc = _region_scale(feats, cfg, p)
    u, v = _grid(p)
    cell = p.region / ns
    # Continuous sub-region coordinates: sub-region j covers grid columns [j*cell, (j+1)*cell) and its
    # centre sits at j, so a sample interpolates between the two nearest sub-region centres.
    bx = (u + p.region / 2.0) / cell - 0.5
    by = (v + p.region / 2.0) / cell - 0.5
    gw = np.exp(-(u * u + v * v) / (2.0 * p.desc_sigma ** 2))
    x0, y0 = np.floor(bx).astype(np.int64), np.floor(by).astype(np.int64)
    fx, fy = bx - x0, by - y0
    # The spatial half of the trilinear weights depends on the grid alone: per corner, each sample's
    # sub-region offset and weight (0 where the corner falls outside the 4x4 grid).
    corners = []
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        yy = y0 + dy
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            xx = x0 + dx
            ok = ((xx >= 0) & (xx < ns) & (yy >= 0) & (yy < ns)).astype(np.float64)
            corners.append(((np.clip(yy, 0, ns - 1) * ns + np.clip(xx, 0, ns - 1)) * nb, wx * wy * ok))
    raw = np.zeros((n, nd))
    bin_rad = 2.0 * math.pi / cfg.ori_bins

    def fill(mag, ori, idx):
        k = len(idx)
        m, b = _sample(mag, ori, xo[idx], yo[idx], theta[idx], sc[idx], p)
        rel = ((b * bin_rad - theta[idx][:, None]) % (2.0 * math.pi)) * (nb / (2.0 * math.pi))
        o0 = np.floor(rel).astype(np.int64)
        fo = rel - o0
        wbase = m * gw[None, :]
        fi = np.arange(k)[:, None] * nd
        obins = [fi + o0 % nb, fi + (o0 + 1) % nb]
        acc = np.zeros(k * nd)
        for cellidx, wxy in corners:
            wsp = wxy[None, :] * wbase
            for ob, wo in zip(obins, (1.0 - fo, fo)):
                acc += np.bincount((ob + cellidx[None, :]).ravel(), weights=(wsp * wo).ravel(), minlength=k * nd)
        raw[idx] = acc.reshape(k, nd)

    _per_octave(orimag, feats, cfg, fill)
    norm = np.linalg.norm(raw, axis=1, keepdims=True)
    vec = raw / np.where(norm > 0, norm, 1.0)
    vec = np.minimum(vec, p.clamp)
    norm = np.linalg.norm(vec, axis=1, keepdims=True)
    vec = vec / np.where(norm > 0, norm, 1.0)
    if p.root:
        # RootSIFT (Hellinger kernel): L1-normalise, square root; the result has unit L2 norm again.
        l1 = vec.sum(axis=1, keepdims=True)
        vec = np.sqrt(vec / np.where(l1 > 0, l1, 1.0))
    desc = np.minimum(np.round(vec * p.quant), 255).astype(np.uint8)
    return theta, desc


def descriptors(orimag, feats, cfg: SiftConfig, params: DescriptorParams = DEFAULT_PARAMS):
    """``(index, angles_rad, desc)``: every descriptor of ``feats``, the software stage's output. One per
    feature (``index = 0..n-1``, in feature order), then, with ``params.ori_peaks``, one per further
    orientation peak (:func:`orientations`); ``index`` names each descriptor's feature. With
    ``params.arithmetic == "int"`` the integer descriptor :func:`golden.descriptor_int.descriptors`
    computes them (same return types: the angles as float radians)."""
    if params.arithmetic == "int":
        return int_descriptors(orimag, feats, cfg, params)
    idx, theta = orientations(orimag, feats, cfg, params)
    _, desc = describe(orimag, np.asarray(feats)[idx], cfg, params, angles=theta)
    return idx, theta, desc
