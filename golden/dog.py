"""Golden DoG block: cascaded separable 7x7 Gaussians, DoG subtraction, octave decimation (IV-C1).

Bit-exact specification of what ``hdl.dog`` computes.

* Each Gaussian is separable: a row pass then a column pass (Fig. 4). Each pass multiplies the 7
  taps by the integer kernel (end taps 0 or 1), sums into an exact integer accumulator and divides by
  the kernel sum N by multiply-and-shift: ``(acc * mult + 2**(shift-1)) >> shift``, clamped to 255.
  Both passes store 8-bit pixels (the column pass's line buffers hold the row pass's 8-bit output).
* Borders: where a pass's 7-tap window does not fit (the first and last 3 columns for the row pass,
  rows for the column pass) the pass outputs its centre tap unchanged. So every image keeps the input
  size and the DoG is exactly 0 on a 3-pixel frame (Kp treats ``kp_border`` pixels as border).
* Cascade (eq. 1-2): ``G0 = K0 * I``, ``G(s+1) = K(s+1) * G(s)``.
* DoG (eq. 3): ``D_s = G(s+1) - G(s)``; unsigned mode keeps ``clip(D, 0, 2**bits-1)`` (negative
  differences dropped, Fig. 5), signed mode clips to the signed range of ``dog_bits``.
* Octave n+1's input is ``G[seed_scale]`` of octave n, decimated: pixels at even x and even y.
"""

from __future__ import annotations

import numpy as np

from .config import SiftConfig

__all__ = ["gauss_pass", "gaussian", "octave_cascade", "dog", "decimate", "pyramid"]


def gauss_pass(img: np.ndarray, kernel, cfg: SiftConfig, axis: int) -> np.ndarray:
    """One 1-D pass along ``axis`` (1 = along a row, 0 = along a column) of an 8-bit image."""
    src = np.asarray(img, dtype=np.int64)
    r = len(kernel) // 2
    n = src.shape[axis]
    out = src.copy()
    if n < len(kernel):
        return out.astype(np.uint8)
    acc = np.zeros_like(np.take(src, range(r, n - r), axis=axis))
    for j, k in enumerate(kernel):
        if k:
            acc += k * np.take(src, range(j, n - 2 * r + j), axis=axis)
    mult, shift = cfg.norm(kernel)
    res = np.minimum((acc * mult + (1 << (shift - 1))) >> shift, 255)
    idx = [slice(None)] * src.ndim
    idx[axis] = slice(r, n - r)
    out[tuple(idx)] = res
    return out.astype(np.uint8)


def gaussian(img: np.ndarray, kernel, cfg: SiftConfig) -> np.ndarray:
    """Separable Gaussian: row pass, then column pass."""
    return gauss_pass(gauss_pass(img, kernel, cfg, axis=1), kernel, cfg, axis=0)


def octave_cascade(img: np.ndarray, octave: int, cfg: SiftConfig) -> np.ndarray:
    """The ``scales`` Gaussian images of one octave, shape (scales, H, W), uint8."""
    g = []
    cur = np.asarray(img, dtype=np.uint8)
    for k in cfg.kernels[octave]:
        cur = gaussian(cur, k, cfg)
        g.append(cur)
    return np.stack(g)


def dog(gauss: np.ndarray, cfg: SiftConfig) -> np.ndarray:
    """DoG images (scales-1, H, W) from the cascade; int16, clipped to the configured width."""
    d = gauss[1:].astype(np.int16) - gauss[:-1].astype(np.int16)
    return np.clip(d, cfg.dog_min, cfg.dog_max).astype(np.int16)


def decimate(img: np.ndarray) -> np.ndarray:
    """Keep pixels at even x and even y (the input of the next octave)."""
    return np.ascontiguousarray(img[0::2, 0::2])


def pyramid(img: np.ndarray, cfg: SiftConfig):
    """Run the whole DoG block: returns ``(gauss, dogs)``, lists indexed by octave."""
    img = np.asarray(img)
    if img.shape != (cfg.height, cfg.width) or img.dtype != np.uint8:
        raise ValueError(f"expected a {cfg.width}x{cfg.height} uint8 image, got shape {img.shape} {img.dtype}")
    gs, ds = [], []
    cur = img
    for o in range(cfg.octaves):
        g = octave_cascade(cur, o, cfg)
        gs.append(g)
        ds.append(dog(g, cfg))
        cur = decimate(g[cfg.seed_scale])
    return gs, ds
