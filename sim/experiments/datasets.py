"""Evaluation data: the DEV set (tuning) and the held-out TEST set, and their ground truth.

The scoring is :mod:`sim.experiments.evaluate`'s. Two sets, never mixed:

* **dev** -- the 35 pairs every parameter of the design was tuned on: the five bundled photographs of
  ``sim/data`` (coffee, camera, astronaut, chelsea, coins), each warped about its centre by the seven
  rotations / scalings of :data:`DEV_TRANSFORMS`. Tune only here.
* **test** -- never looked at while choosing a parameter. Two kinds of pairs, all from data shipped
  inside the scikit-image wheel (``skimage/data``; licences in :data:`TEST_IMAGES` and README
  "Licence"):

  1. *synthetic*: ten photographs of content the dev set lacks (texture, text, outdoor, indoor with
     motion blur, low contrast, astronomy, medical, microscopy), each warped by the eight
     :data:`TEST_TRANSFORMS`: rotations, a scaling, a rotation + scaling, a perspective (out-of-plane)
     warp, and two photometric changes (a lighting change; low light with sensor noise), all with a
     known homography. The angles and scales deliberately differ from the dev set's.
  2. *real*: the rectified stereo pair of the Middlebury 2014 "Motorcycle" scene with its ground-truth
     disparity (``motorcycle_left/right.png`` + ``motorcycle_disp.npz``): a true viewpoint change with
     depth, occlusions and the two cameras' own noise. Three pairs: the whole frame, a zoomed crop,
     and the whole frame with the right image rotated by 20 degrees.

Frames are 320x240 grey: colour is converted with ``cv2.cvtColor`` (BGR to grey, as
:mod:`sim.io` does), the image is centre-cropped to 4:3 and resized with ``cv2.INTER_AREA`` when it
shrinks, ``cv2.INTER_LINEAR`` when it grows (``text.png`` and ``page.png`` are smaller than 320x240:
their crops are enlarged 1.40x and 1.26x), as ``sim/data/LICENSES.txt`` describes for the dev set.

Photometric models (both documented in :func:`lighting_change` and :func:`low_light`):

* ``light``: B is A rotated by 10 degrees and then lit differently: a gamma of 1.3 and an
  illumination ramp from 0.45 (top-left) to 1.0 (bottom-right): ``B = 255 (B0/255)^1.3 L(x, y)``.
* ``lowlight``: A and B (B rotated by 10 degrees) are both re-exposed at 1/16 of the light of the
  original scene: linearise (gamma 2.2), Poisson shot noise with 250 electrons at white, Gaussian read
  noise of 3 electrons, a brightness of 1/4 of the original (a camera's gain), gamma 2.2 again, 8 bits.
  A and B get independent noise (fixed seeds).

Ground truth. Each pair has a ground-truth map ``gt(pts_a) -> (pts_in_b, valid)``:

* homography pairs: ``H`` (A's pixel coordinates, pixel centres at integers, to B's); always valid;
* stereo pairs: ``x_b = x_a - d(x_a, y_a) s`` (+ the crop offset), ``y_b = y_a`` where ``d`` is the
  full-resolution disparity looked up at the full-resolution pixel nearest the feature (no resizing
  of the disparity map, so no averaging across depth edges) and ``s`` the resize factor; then the
  optional rotation of B. A point is *invalid* (no ground truth) when its disparity is unknown
  (``inf`` in Middlebury's map, 7.3 % of the pixels) or when it is occluded in the right view
  (a pixel of the left image with a disparity larger by more than 1 lands on the same right-image
  pixel: a z-buffer along each row; 5.2 % of the pixels).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import skimage

from golden.match import apply_homography

from ..io import DATA, resize_frame

__all__ = ["WIDTH", "HEIGHT", "SETS", "DEV_IMAGES", "DEV_TRANSFORMS", "TEST_IMAGES", "TEST_TRANSFORMS", "Pair",
           "Homography", "Stereo", "dev_pairs", "test_pairs", "pairs", "to_frame", "warp", "lighting_change",
           "low_light"]

WIDTH, HEIGHT = 320, 240
DEV_DIR = DATA
SKIMAGE_DATA = Path(skimage.__file__).resolve().parent / "data"
SETS = ("dev", "test")

# ----------------------------------------------------------------------------------------------- sets
DEV_IMAGES = ("coffee", "camera", "astronaut", "chelsea", "coins")
#: name -> (rotation in degrees, counter-clockwise as displayed; scale), about the image centre.
DEV_TRANSFORMS = {
    "rot15": (15.0, 1.0),
    "rot30": (30.0, 1.0),
    "rot45": (45.0, 1.0),
    "rot90": (90.0, 1.0),
    "scale0.7": (0.0, 0.7),
    "scale0.8": (0.0, 0.8),
    "rot30+scale0.8": (30.0, 0.8),
}

#: name -> (file in skimage/data, content, source and licence as skimage's documentation states it).
TEST_IMAGES = {
    "grass": ("grass.png", "texture",
              "DeviantArt linolafett 'Grass-01', CC0 (cropped, grey, by scikit-image)"),
    "gravel": ("gravel.png", "texture", "CC0Textures 'Gravel04', CC0"),
    "text": ("text.png", "text", "Wikipedia File:Corner.png, public domain"),
    "page": ("page.png", "text, uneven illumination", "scanned page, bundled with scikit-image"),
    "rocket": ("rocket.jpg", "outdoor", "SpaceX, DSCOVR launch on Falcon 9, public domain"),
    "clock": ("clock_motion.png", "indoor, motion blur", "Stefan van der Walt, public domain"),
    "moon": ("moon.png", "low contrast", "surface of the moon, bundled with scikit-image"),
    "hubble": ("hubble_deep_field.jpg", "astronomy, dark", "NASA Hubble eXtreme Deep Field, public domain"),
    "retina": ("retina.jpg", "medical", "Mikael Haggstrom, fundus photograph, CC0"),
    "ihc": ("ihc.png", "microscopy", "immunohistochemistry (CMMI), no known copyright restrictions"),
}
STEREO_FILES = ("motorcycle_left.png", "motorcycle_right.png", "motorcycle_disp.npz")
STEREO_SOURCE = ("Middlebury 2014 stereo 'Motorcycle' (Scharstein et al., GCPR 2014), down-sampled 4x by "
                 "scikit-image; bundled with scikit-image")

#: name -> dict(angle, scale, persp (4 destination corners or None), photo (None | "light" | "lowlight")).
#: Angles and scales differ from the dev set's on purpose.
_W1, _H1 = WIDTH - 1, HEIGHT - 1
TEST_TRANSFORMS = {
    "rot10": dict(angle=10.0, scale=1.0),
    "rot25": dict(angle=25.0, scale=1.0),
    "rot60": dict(angle=60.0, scale=1.0),
    "scale0.75": dict(angle=0.0, scale=0.75),
    "rot20+scale0.9": dict(angle=20.0, scale=0.9),
    # out-of-plane tilt: the right edge recedes (shorter and moved left)
    "persp": dict(persp=((8.0, 8.0), (_W1 - 36.0, 30.0), (_W1 - 36.0, _H1 - 30.0), (8.0, _H1 - 8.0))),
    "light": dict(angle=10.0, scale=1.0, photo="light"),
    "lowlight": dict(angle=10.0, scale=1.0, photo="lowlight"),
}


# -------------------------------------------------------------------------------------- ground truth
@dataclass(frozen=True)
class Homography:
    """Ground truth of a planar pair: ``H`` maps A's pixel coordinates to B's; every point is valid."""
    H: np.ndarray
    kind: str = "homography"

    def __call__(self, pts):
        q = apply_homography(self.H, pts)
        return q, np.isfinite(q).all(axis=1)


@dataclass(frozen=True)
class Stereo:
    """Ground truth of a rectified stereo pair cut from full-resolution images.

    A is the left image's crop at ``(xa0, y0)``, B the right image's crop at ``(xb0, y0)``, both of
    size ``(cw, ch)`` resized by ``(sx, sy)`` to the frame; ``disp`` is the full-resolution disparity of
    the left image (``x_right = x_left - d``), ``bad`` the full-resolution pixels without ground truth
    (unknown disparity or occluded in the right view). ``post`` (3x3) is applied to B's frame after
    (e.g. a rotation of the right image)."""
    disp: np.ndarray
    bad: np.ndarray
    xa0: int
    xb0: int
    y0: int
    sx: float
    sy: float
    post: np.ndarray | None = None
    kind: str = "stereo"

    def __call__(self, pts):
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        # frame pixel -> full-resolution left pixel (pixel centres at integers in both)
        xf = (p[:, 0] + 0.5) / self.sx - 0.5 + self.xa0
        yf = (p[:, 1] + 0.5) / self.sy - 0.5 + self.y0
        h, w = self.disp.shape
        xi = np.clip(np.floor(xf + 0.5).astype(np.int64), 0, w - 1)
        yi = np.clip(np.floor(yf + 0.5).astype(np.int64), 0, h - 1)
        d = self.disp[yi, xi].astype(np.float64)
        valid = ~self.bad[yi, xi] & np.isfinite(d)
        d = np.where(valid, d, 0.0)
        q = np.c_[p[:, 0] + (self.xa0 - self.xb0 - d) * self.sx, p[:, 1]]
        if self.post is not None:
            q = apply_homography(self.post, q)
        return q, valid


def occluded_in_right(disp: np.ndarray, slack: float = 1.0) -> np.ndarray:
    """Left-image pixels hidden in the right view: along each row, pixel x lands at x - d; it is
    occluded when another pixel with a disparity larger by more than ``slack`` lands on the same
    (rounded) right-image column (a z-buffer on disparity)."""
    h, w = disp.shape
    ok = np.isfinite(disp)
    ys, xs = np.nonzero(ok)
    d = disp[ys, xs].astype(np.float64)
    col = np.floor(xs - d + 0.5).astype(np.int64)
    inb = (col >= 0) & (col < w)
    zbuf = np.full((h, w), -np.inf)
    np.maximum.at(zbuf, (ys[inb], col[inb]), d[inb])
    occ = np.zeros((h, w), dtype=bool)
    occ[ys[inb], xs[inb]] = d[inb] < zbuf[ys[inb], col[inb]] - slack
    return occ


# ---------------------------------------------------------------------------------------------- pairs
@dataclass
class Pair:
    """One image pair of a set: ``a``, ``b`` (uint8 320x240), its ground truth and its labels."""
    set: str
    image: str          # the source photograph (or "motorcycle")
    transform: str      # the transform's name (the row of the tables)
    a: np.ndarray
    b: np.ndarray
    gt: Callable
    kind: str           # "homography" | "stereo"
    category: str = ""
    a_id: str = ""      # frames shared between pairs (the dev set's A images) share this id
    b_id: str = ""

    @property
    def name(self) -> str:
        return f"{self.image}/{self.transform}"


def _grey(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return img
    code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(img, code)


def crop43(h: int, w: int):
    """``(x0, y0, cw, ch)``: the centred 4:3 crop of an ``h`` x ``w`` image."""
    if w * 3 > h * 4:
        ch, cw = h, int(round(h * 4 / 3))
    else:
        cw, ch = w, int(round(w * 3 / 4))
    return (w - cw) // 2, (h - ch) // 2, cw, ch


def _resize(img, w=WIDTH, h=HEIGHT):
    ih, iw = img.shape[:2]
    if (iw, ih) == (w, h):
        return np.ascontiguousarray(img)
    interp = cv2.INTER_AREA if iw > w or ih > h else cv2.INTER_LINEAR
    return cv2.resize(img, (w, h), interpolation=interp)


def to_frame(img: np.ndarray) -> np.ndarray:
    """Grey 320x240 uint8 frame: centre crop to 4:3, INTER_AREA to shrink / INTER_LINEAR to grow."""
    g = _grey(img)
    if g.dtype != np.uint8:
        raise ValueError(f"expected an 8-bit image, got {g.dtype}")
    x0, y0, cw, ch = crop43(*g.shape)
    return _resize(g[y0:y0 + ch, x0:x0 + cw])


def read_skimage(fname: str) -> np.ndarray:
    img = cv2.imread(str(SKIMAGE_DATA / fname), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"cannot read {SKIMAGE_DATA / fname}")
    return img


def warp(img: np.ndarray, angle_deg: float = 0.0, scale: float = 1.0, persp=None):
    """``(B, H)``: ``img`` rotated by ``angle_deg`` (counter-clockwise as displayed) and scaled by
    ``scale`` about its centre (pixel centres at integers, so the centre is ((W-1)/2, (H-1)/2)), same
    size, zero fill; or warped by the perspective map sending the frame's corners (TL, TR, BR, BL) to
    ``persp``. ``H`` maps A's pixel coordinates to B's."""
    h, w = img.shape
    if persp is not None:
        src = np.float32([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])
        H = cv2.getPerspectiveTransform(src, np.float32(persp)).astype(np.float64)
        B = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=0)
        return B, H
    M = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), angle_deg, scale)
    B = cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return B, np.vstack([M, [0.0, 0.0, 1.0]])


def lighting_change(img: np.ndarray, gamma: float = 1.3, lo: float = 0.45, hi: float = 1.0) -> np.ndarray:
    """A lighting change: tone curve ``(I/255)^gamma`` times an illumination ramp that rises linearly
    from ``lo`` at the top-left corner to ``hi`` at the bottom-right one; rounded to 8 bits."""
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    ramp = lo + (hi - lo) * (xx + yy) / float(w + h - 2)
    out = 255.0 * (img.astype(np.float64) / 255.0) ** gamma * ramp
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def low_light(img: np.ndarray, seed: int, electrons: float = 250.0, read_noise: float = 3.0,
              brightness: float = 0.25, gamma: float = 2.2) -> np.ndarray:
    """A low-light exposure of the scene ``img``: linear light ``(I/255)^gamma``; Poisson shot noise
    with ``electrons`` at white (1/16 of a 4000-electron full well); Gaussian read noise
    ``read_noise`` electrons; output brightness ``brightness`` of the original (the camera's gain);
    gamma again; 8 bits. ``seed`` fixes the noise."""
    rng = np.random.default_rng(seed)
    lin = (img.astype(np.float64) / 255.0) ** gamma
    e = rng.poisson(lin * electrons).astype(np.float64) + rng.normal(0.0, read_noise, img.shape)
    out = np.clip(e / electrons * brightness, 0.0, 1.0) ** (1.0 / gamma)
    return np.clip(np.round(255.0 * out), 0, 255).astype(np.uint8)


def dev_pairs(size=(WIDTH, HEIGHT)) -> list:
    """The 35 dev pairs (5 photographs x 7 transforms); ``size`` = (w, h) resizes the photographs first
    (for experiments on other frame sizes; the set proper is 320x240)."""
    out = []
    for name in DEV_IMAGES:
        a = cv2.imread(str(DEV_DIR / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
        if a is None or a.shape != (HEIGHT, WIDTH):
            raise ValueError(f"{DEV_DIR / name}.png: missing or not {WIDTH}x{HEIGHT}")
        if tuple(size) != (WIDTH, HEIGHT):
            a = resize_frame(a, *size)
        for t, (angle, scale) in DEV_TRANSFORMS.items():
            b, H = warp(a, angle, scale)
            out.append(Pair("dev", name, t, a, b, Homography(H), "homography", "dev photograph",
                            a_id=f"dev/{name}", b_id=f"dev/{name}/{t}"))
    return out


def _test_synthetic() -> list:
    out = []
    for k, (name, (fname, cat, _)) in enumerate(TEST_IMAGES.items()):
        a0 = to_frame(read_skimage(fname))
        for j, (t, spec) in enumerate(TEST_TRANSFORMS.items()):
            b, H = warp(a0, spec.get("angle", 0.0), spec.get("scale", 1.0), spec.get("persp"))
            a, a_id = a0, f"test/{name}"
            photo = spec.get("photo")
            if photo == "light":
                b = lighting_change(b)
            elif photo == "lowlight":
                seed = 1000 + 10 * k
                a, a_id = low_light(a0, seed), f"test/{name}/lowlight-A"
                b = low_light(b, seed + 1)
            out.append(Pair("test", name, t, a, b, Homography(H), "homography", cat,
                            a_id=a_id, b_id=f"test/{name}/{t}"))
    return out


def _test_stereo() -> list:
    left = _grey(read_skimage(STEREO_FILES[0]))
    right = _grey(read_skimage(STEREO_FILES[1]))
    with np.load(SKIMAGE_DATA / STEREO_FILES[2]) as z:
        disp = z[z.files[0]].astype(np.float64)
    bad = ~np.isfinite(disp) | (disp <= 0) | occluded_in_right(disp)
    h, w = left.shape
    out = []

    def pair(tname, xa0, xb0, y0, cw, ch, angle=0.0):
        a = _resize(left[y0:y0 + ch, xa0:xa0 + cw])
        b = _resize(right[y0:y0 + ch, xb0:xb0 + cw])
        post = None
        if angle:
            b, post = warp(b, angle, 1.0)
        gt = Stereo(disp, bad, xa0, xb0, y0, WIDTH / cw, HEIGHT / ch, post)
        out.append(Pair("test", "motorcycle", tname, a, b, gt, "stereo", "real stereo (viewpoint)",
                        a_id=f"test/motorcycle/{tname}-A", b_id=f"test/motorcycle/{tname}-B"))

    x0, y0, cw, ch = crop43(h, w)
    pair("stereo", x0, x0, y0, cw, ch)
    # zoomed: a 371x278 crop (0.86x), the right crop shifted by the median disparity so that they overlap
    med = int(round(float(np.median(disp[~bad]))))
    zw, zh = 371, 278
    zx, zy = (w - zw) // 2 + med // 2, (h - zh) // 2
    pair("stereo-zoom", zx, zx - med, zy, zw, zh)
    pair("stereo+rot20", x0, x0, y0, cw, ch, angle=20.0)
    for p in out:                   # the two whole-frame pairs share their A frame
        if p.transform in ("stereo", "stereo+rot20"):
            p.a_id = "test/motorcycle/stereo-A"
    return out


def test_pairs() -> list:
    """The held-out pairs: 10 photographs x 8 transforms, then the 3 stereo pairs."""
    return _test_synthetic() + _test_stereo()


test_pairs.__test__ = False     # not a pytest test


def pairs(set_name: str, size=(WIDTH, HEIGHT)) -> list:
    """The pairs of set ``set_name`` ("dev" or "test"); the dev set also at another ``size``."""
    if set_name == "dev":
        return dev_pairs(size)
    if set_name == "test":
        if tuple(size) != (WIDTH, HEIGHT):
            raise ValueError(f"the test set is {WIDTH}x{HEIGHT} frames, not {size[0]}x{size[1]}")
        return test_pairs()
    raise ValueError(f"unknown set {set_name!r} (dev or test)")
