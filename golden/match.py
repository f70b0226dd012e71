"""Descriptor matching and its ground truth (V-A).

The paper matches on the NIOS II with the BBF algorithm of Beis and Lowe [27], "as suggested in the
original SIFT paper". Here BBF is OpenCV's FLANN randomised kd-trees (a best-bin-first search over
several trees with a bounded number of leaf checks) and the ambiguity rejection is Lowe's ratio
test: keep a match when the nearest neighbour is closer than ``ratio`` times the second nearest.

A match is *correct* when the known homography maps A's point within ``tol`` pixels of B's point.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

__all__ = ["FLANN_TREES", "FLANN_CHECKS", "nearest_two", "match", "distinct", "match_errors", "correct_matches",
           "apply_homography", "read_homography"]

FLANN_KDTREE = 1
FLANN_TREES = 4       #: randomised kd-trees
FLANN_CHECKS = 128    #: leaves examined per query; ample for a few hundred 128-D points


#: Lowe's ratio-test threshold used by default everywhere (CLI, evaluation). Stricter than Lowe's 0.8:
#: the paper's SLAM use wants few false positives (V-A); 0.6 keeps ~14 % of features matched (the
#: paper: 135 of 630); README "Accuracy" reports 0.7 and 0.8 beside it.
MATCH_RATIO = 0.6


def nearest_two(desc_a, desc_b):
    """``(nn, d1, d2)``, each of shape (len(desc_a),): the nearest B descriptor of every A one and the
    distances to its nearest and second-nearest (FLANN kd-trees, fixed seed); ``nn = -1`` and
    ``d1 = d2 = inf`` where B has fewer than two descriptors. Lowe's test at ratio r is ``d1 < r d2``."""
    a = np.asarray(desc_a, dtype=np.float32)
    b = np.asarray(desc_b, dtype=np.float32)
    if a.ndim != 2 or b.ndim != 2 or (a.size and b.size and a.shape[1] != b.shape[1]):
        raise ValueError(f"descriptors must be 2-D with equal widths, got {a.shape} and {b.shape}")
    n = len(a)
    nn = np.full(n, -1, np.int64)
    d1 = np.full(n, np.inf)
    d2 = np.full(n, np.inf)
    if n == 0 or len(b) < 2:
        return nn, d1, d2
    # FLANN's kd-tree construction is randomised; a fixed seed makes a run reproducible.
    cv2.setRNGSeed(0)
    flann = cv2.FlannBasedMatcher(dict(algorithm=FLANN_KDTREE, trees=FLANN_TREES), dict(checks=FLANN_CHECKS))
    for m in flann.knnMatch(np.ascontiguousarray(a), np.ascontiguousarray(b), k=2):
        if len(m) == 2:
            i = m[0].queryIdx
            nn[i], d1[i], d2[i] = m[0].trainIdx, m[0].distance, m[1].distance
    return nn, d1, d2


def match(desc_a, desc_b, ratio: float = MATCH_RATIO) -> np.ndarray:
    """Index pairs ``(i_a, i_b)`` (int array, shape (m, 2)) of matches A -> B passing the ratio test.

    The ratio test needs two neighbours, so when B has fewer than two descriptors nothing matches."""
    nn, d1, d2 = nearest_two(desc_a, desc_b)
    i = np.flatnonzero((nn >= 0) & (d1 < ratio * d2))
    return np.c_[i, nn[i]].astype(np.int64).reshape(-1, 2)


def distinct(records) -> np.ndarray:
    """Indices of the records (:data:`golden.features.DESCRIPTOR_DTYPE`, in
    :func:`golden.features.sort_descriptors` order) to match: one of each set of twins, the records that
    are equal in everything but ``moves``. Kp emits such twins when two candidates refine to the same
    point (the same position, offsets, contrast and so the same descriptors), and the hardware describes
    both; left in, each twin is the other's second-nearest neighbour at distance 0, so Lowe's ratio test
    would reject both. The first of each set (in canonical order) is kept."""
    r = np.asarray(records)
    if len(r) == 0:
        return np.arange(0)
    key = r.copy()
    key["moves"] = 0
    _, first = np.unique(key.view(np.dtype((np.void, key.dtype.itemsize))), return_index=True)
    return np.sort(first)


def apply_homography(H, pts) -> np.ndarray:
    """Map (n, 2) points through the 3x3 homography ``H``."""
    p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    q = np.c_[p, np.ones(len(p))] @ np.asarray(H, dtype=np.float64).T
    return q[:, :2] / q[:, 2:3]


def match_errors(pts_a, pts_b, H) -> np.ndarray:
    """Distance in pixels, per match, between ``H @ pts_a[i]`` and ``pts_b[i]``.

    ``pts_a`` and ``pts_b`` are the (m, 2) matched points (x, y), row i of each being match i."""
    a = np.asarray(pts_a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(pts_b, dtype=np.float64).reshape(-1, 2)
    if len(a) != len(b):
        raise ValueError(f"pts_a and pts_b must have one row per match, got {len(a)} and {len(b)}")
    return np.hypot(*(apply_homography(H, a) - b).T)


def correct_matches(pts_a, pts_b, H, tol: float = 3.0) -> np.ndarray:
    """Boolean per match: ``H @ pts_a[i]`` lies within ``tol`` pixels of ``pts_b[i]``."""
    return match_errors(pts_a, pts_b, H) <= tol


def read_homography(path) -> np.ndarray:
    """Read a 3x3 homography written by ``numpy.savetxt`` (three rows of three numbers).

    Raises ``ValueError`` naming the file when it is missing, not numeric, not 3x3, not finite or
    singular."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise ValueError(f"cannot read homography file {path!r}: {e.strerror or e}") from e
    rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if len(rows) != 3 or any(len(r) != 3 for r in rows):
        shape = [len(r) for r in rows]
        raise ValueError(f"homography file {path!r} must hold 3 rows of 3 numbers, got rows of lengths {shape}")
    try:
        H = np.array([[float(t) for t in r] for r in rows])
    except ValueError as e:
        raise ValueError(f"homography file {path!r} holds a non-numeric entry: {e}") from e
    if not np.all(np.isfinite(H)):
        raise ValueError(f"homography file {path!r} holds a non-finite entry")
    if abs(np.linalg.det(H)) < 1e-12:
        raise ValueError(f"homography in {path!r} is singular")
    return H
