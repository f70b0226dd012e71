"""Accuracy of the golden pipeline against the PC reference (OpenCV SIFT), side by side (V-A, Fig. 11).

The paper matched 30 camera image pairs related by rotation and scale and reported 630 features,
135 matches, 95.74 % correct (V-A). We score image pairs with a known ground truth
(:mod:`sim.experiments.datasets`: the development set, tuned on, and the held-out test set), for both
detectors: the golden model (= the RTL) + :mod:`golden.descriptor` (the software stage, extra
orientations included), and OpenCV's ``SIFT_create()`` with its defaults, each matched by the same
FLANN search (:func:`golden.match.nearest_two`) and Lowe's ratio test at the *same* ratios
(:data:`RATIOS`: 0.6, 0.7, 0.8).

Per method and pair, with ``tol`` = 3 px:

* features in A and in B;
* ``mapped_inside``: A's features with valid ground truth whose true position lies inside B
  (``margin`` px from its edges); ``repeated``: those with a B feature within ``tol``; repeatability =
  repeated / mapped_inside;
* ``chance``: the fraction of B's frame within ``tol`` of some B feature, the repeatability of points
  placed at random (a detector with 900 features per frame covers ~30 % of the frame at 3 px, one with
  360 ~13 %: read repeatability beside it);
* per ratio: matches; *unverifiable* matches (A's point has no valid ground truth, stereo only;
  excluded from the rate); correct (error <= tol); near misses (tol < error <= 2 tol: localisation
  rather than descriptor); far misses (the rest); rate = correct / verifiable matches; **recall** =
  correct / repeated. A correct match needs a B feature within tol of A's true position, so only a
  repeated A feature can give one, and each A feature gives at most one match (A -> B search):
  ``correct <= repeated``, and recall is the fraction of the correspondences the detector made
  available that the descriptor and the ratio test found: a low-recall, high-precision setting cannot
  pass for a good one.

Pooling over pairs sums the counts (rates of the sums, as the paper's 95.74 % is over all its pairs).

``siftrtl evaluate --set-name dev|test`` prints the tables; ``siftrtl bench golden`` runs
:func:`bench_golden`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np

from golden.config import DEFAULT, SiftConfig
from golden.descriptor import DEFAULT_PARAMS, DescriptorParams, descriptors
from golden.features import feature_positions
from golden.match import nearest_two
from golden.pipeline import run

from ..io import DATA, PHOTOS
from .datasets import DEV_TRANSFORMS, SETS, Pair
from .datasets import pairs as set_pairs

__all__ = ["DATA", "IMAGES", "TRANSFORMS", "RATIOS", "METHODS", "load_image", "golden_features",
           "opencv_features", "score_pair", "pool", "evaluate", "format_table", "format_groups", "bench_golden",
           "format_bench_golden"]

IMAGES = PHOTOS
TRANSFORMS = DEV_TRANSFORMS
#: The ratios every accuracy table reports, for golden and OpenCV alike.
RATIOS = (0.6, 0.7, 0.8)
METHODS = ("golden", "opencv")
LABELS = {"golden": "golden", "opencv": "OpenCV"}


def load_image(name_or_path, cfg: SiftConfig = DEFAULT) -> np.ndarray:
    """A grey uint8 image of the configured size from ``sim/data/<name>.png`` or a path."""
    p = Path(name_or_path)
    if not p.suffix:
        p = DATA / f"{name_or_path}.png"
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"cannot read image {str(p)!r}")
    if img.shape != (cfg.height, cfg.width):
        raise ValueError(f"{p} is {img.shape[1]}x{img.shape[0]}, expected {cfg.width}x{cfg.height}")
    return img


def golden_features(img: np.ndarray, cfg: SiftConfig = DEFAULT, params: DescriptorParams = DEFAULT_PARAMS,
                    frame=None):
    """``(pts (n, 2) input pixels, desc (n, 128) uint8, octave (n,), keypoints)``: every descriptor of the
    golden pipeline (:func:`golden.descriptor.descriptors`: a feature with extra orientation peaks gives
    several) and the number of features (keypoints) they describe. ``frame`` (a
    :class:`golden.pipeline.GoldenFrame` of ``img``) skips the detection."""
    fr = run(img, cfg) if frame is None else frame
    idx, _, desc = descriptors(fr.orimag, fr.features, cfg, params)
    xi, yi = feature_positions(fr.features, cfg.kp_frac_bits)[:2]
    return np.c_[xi, yi][idx], desc, np.asarray(fr.features["octave"], dtype=np.int64)[idx], len(fr.features)


_SIFT = None


def opencv_features(img: np.ndarray):
    """``(pts, desc, octave, keypoints)`` of OpenCV SIFT with its default parameters (the PC reference);
    octave from the keypoint's packed field, -1 for the doubled image; ``keypoints`` counts the distinct
    detections (OpenCV repeats a keypoint for each extra orientation)."""
    global _SIFT
    if _SIFT is None:
        _SIFT = cv2.SIFT_create()
    kps, desc = _SIFT.detectAndCompute(img, None)
    pts = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2)
    octv = np.array([(k.octave & 255) if (k.octave & 255) < 128 else (k.octave & 255) - 256 for k in kps],
                    dtype=np.int64)
    if desc is None:
        desc = np.zeros((0, 128), dtype=np.float32)
    return pts, desc, octv, len({(k.pt, k.size, k.octave) for k in kps})


def _coverage(pts_b, shape, tol):
    """Fraction of the frame within ``tol`` of some point (discs rasterised at 1/16 pixel)."""
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    r = int(round(tol * 16))
    for x, y in np.asarray(pts_b, dtype=np.float64).reshape(-1, 2):
        cv2.circle(mask, (int(round(x * 16)), int(round(y * 16))), r, 1, -1, lineType=cv2.LINE_8, shift=4)
    return float(mask.mean())


_COUNTS = ("matches", "unverifiable", "correct", "near_misses")


def score_pair(pair: Pair, pts_a, desc_a, pts_b, desc_b, ratios=RATIOS, tol: float = 3.0,
               margin: float = 0.0, octave_a=None, octaves=(0, 1, 2), keypoints=None) -> dict:
    """Counts of one method on one pair (see the module docstring). ``octave_a`` (one int per A
    feature) adds ``per_octave`` counts; ``keypoints`` = (A's, B's) detections behind the descriptors
    (default: one per descriptor)."""
    h, w = pair.b.shape
    pa = np.asarray(pts_a, dtype=np.float64).reshape(-1, 2)
    pb = np.asarray(pts_b, dtype=np.float64).reshape(-1, 2)
    ma, valid = pair.gt(pa)
    inside = valid & (ma[:, 0] >= margin) & (ma[:, 0] <= w - 1 - margin) \
        & (ma[:, 1] >= margin) & (ma[:, 1] <= h - 1 - margin)
    rep = np.zeros(len(pa), dtype=bool)
    if len(pb) and inside.any():
        idx = np.flatnonzero(inside)
        best = np.full(len(idx), np.inf)
        for k in range(0, len(pb), 512):            # bounded memory
            q = pb[k:k + 512]
            d = np.hypot(ma[idx, None, 0] - q[None, :, 0], ma[idx, None, 1] - q[None, :, 1])
            best = np.minimum(best, d.min(axis=1))
        rep[idx] = best <= tol
    nn, d1, d2 = nearest_two(desc_a, desc_b)
    has = nn >= 0
    err = np.full(len(pa), np.inf)
    if has.any():
        err[has] = np.hypot(*(ma[has] - pb[nn[has]]).T)
    ka, kb = (len(pa), len(pb)) if keypoints is None else keypoints
    out = {"features_a": int(len(pa)), "features_b": int(len(pb)), "keypoints_a": int(ka), "keypoints_b": int(kb),
           "valid_a": int(valid.sum()),
           "mapped_inside": int(inside.sum()), "repeated": int(rep.sum()),
           "chance": _coverage(pb, (h, w), tol), "by_ratio": {}}
    oct_a = None if octave_a is None else np.asarray(octave_a).reshape(-1)
    if oct_a is not None:
        out["per_octave"] = {str(o): {"features_a": int((oct_a == o).sum()),
                                      "mapped_inside": int((inside & (oct_a == o)).sum()),
                                      "repeated": int((rep & (oct_a == o)).sum()), "by_ratio": {}}
                             for o in octaves}
    for r in ratios:
        m = has & (d1 < r * d2)
        ver = m & valid
        ok = ver & (err <= tol)
        near = ver & (err > tol) & (err <= 2 * tol)
        sel = {"matches": m, "unverifiable": m & ~valid, "correct": ok, "near_misses": near}
        out["by_ratio"][f"{r:g}"] = {k: int(v.sum()) for k, v in sel.items()}
        if oct_a is not None:
            for o in octaves:
                out["per_octave"][str(o)]["by_ratio"][f"{r:g}"] = {
                    k: int((v & (oct_a == o)).sum()) for k, v in sel.items()}
    return out


def _rates(c: dict, repeated: int) -> dict:
    ver = c["matches"] - c["unverifiable"]
    c = dict(c)
    c["rate"] = c["correct"] / ver if ver else 0.0
    c["recall"] = c["correct"] / repeated if repeated else 0.0
    c["far_misses"] = ver - c["correct"] - c["near_misses"]
    return c


def pool(rows: list) -> dict:
    """Pooled figures of a list of :func:`score_pair` dicts (sums; rates of the sums). ``min_features``
    is the fewest descriptors of any frame (A or B) of the rows, ``min_keypoints`` the fewest detections."""
    def s(k):
        return int(sum(r[k] for r in rows))

    n = len(rows)
    out = {"pairs": n, "features_a": s("features_a"), "features_b": s("features_b"),
           "features_per_frame": (s("features_a") + s("features_b")) / (2 * n) if n else 0.0,
           "min_features": int(min([min(r["features_a"], r["features_b"]) for r in rows], default=0)),
           "min_keypoints": int(min([min(r["keypoints_a"], r["keypoints_b"]) for r in rows], default=0)),
           "keypoints_per_frame": (s("keypoints_a") + s("keypoints_b")) / (2 * n) if n else 0.0,
           "mapped_inside": s("mapped_inside"), "repeated": s("repeated"),
           "chance": float(np.mean([r["chance"] for r in rows])) if rows else 0.0, "by_ratio": {}}
    out["repeatability"] = out["repeated"] / out["mapped_inside"] if out["mapped_inside"] else 0.0
    ratios = list(rows[0]["by_ratio"]) if rows else []
    for r in ratios:
        c = {k: int(sum(x["by_ratio"][r][k] for x in rows)) for k in _COUNTS}
        out["by_ratio"][r] = _rates(c, out["repeated"])
    if rows and "per_octave" in rows[0]:
        po = {}
        for o in rows[0]["per_octave"]:
            sub = [x["per_octave"][o] for x in rows]
            d = {k: int(sum(x[k] for x in sub)) for k in ("features_a", "mapped_inside", "repeated")}
            d["repeatability"] = d["repeated"] / d["mapped_inside"] if d["mapped_inside"] else 0.0
            d["by_ratio"] = {r: _rates({k: int(sum(x["by_ratio"][r][k] for x in sub)) for k in _COUNTS},
                                       d["repeated"]) for r in ratios}
            po[o] = d
        out["per_octave"] = po
    return out


def evaluate(set_name: str = "dev", images=None, transforms=None, cfg: SiftConfig = DEFAULT,
             params: DescriptorParams = DEFAULT_PARAMS, ratios=RATIOS, tol: float = 3.0, margin: float = 0.0,
             opencv: bool = True, per_octave: bool = False, progress: bool = True, pairs=None) -> dict:
    """Golden vs OpenCV over the pairs of ``set_name`` ("dev" or "test"), or over ``pairs`` (a list of
    :class:`~sim.experiments.datasets.Pair`); ``images`` / ``transforms``: keep only the pairs of those
    photographs / transform names. Frames shared between pairs (``a_id``) are extracted once.

    Returns ``{"set", "pairs": [{"image", "transform", "kind", "category", "golden": counts, "opencv":
    counts}], "per_transform": {name: {method: pooled}}, "per_image": {...}, "average": {method:
    pooled}, "settings": {...}}``; pooled figures by ratio under ``["by_ratio"]["0.6"]`` etc."""
    if pairs is None:
        if set_name not in SETS:
            raise ValueError(f"unknown set {set_name!r} (known: {', '.join(SETS)})")
        pairs = set_pairs(set_name, (cfg.width, cfg.height))
    if images is not None:
        pairs = [p for p in pairs if p.image in set(images)]
    if transforms is not None:
        pairs = [p for p in pairs if p.transform in set(transforms)]
    if not pairs:
        raise ValueError("no pairs to evaluate (check --images / transforms)")
    methods = METHODS if opencv else METHODS[:1]
    extract = {"golden": lambda im: golden_features(im, cfg, params), "opencv": opencv_features}
    try:
        from tqdm import tqdm
        bar = tqdm(total=len(pairs), desc=f"{set_name} pairs", unit="pair", disable=not progress, leave=False)
    except ImportError:  # tqdm is a dependency; keep working without it all the same
        bar = None
    rows, cache = [], {}
    for pr in pairs:
        row = {"image": pr.image, "transform": pr.transform, "kind": pr.kind, "category": pr.category}
        for meth in methods:
            key = (meth, pr.a_id or id(pr.a))
            if key not in cache:
                cache[key] = extract[meth](pr.a)
            pa, da, oa, ka = cache[key]
            pb, db, _, kb = extract[meth](pr.b)
            row[meth] = score_pair(pr, pa, da, pb, db, ratios, tol, margin, octave_a=oa if per_octave else None,
                                   keypoints=(ka, kb))
        rows.append(row)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(pr.name)
    if bar is not None:
        bar.close()
    def group(key):
        return {v: {m: pool([r[m] for r in rows if r[key] == v]) for m in methods}
                for v in dict.fromkeys(r[key] for r in rows)}

    return {"set": set_name, "pairs": rows, "per_transform": group("transform"), "per_image": group("image"),
            "average": {m: pool([r[m] for r in rows]) for m in methods},
            "settings": {"ratios": [float(r) for r in ratios], "tol": tol, "margin": margin,
                         "params": params.__dict__.copy(), "config": {k: v for k, v in cfg.summary().items()
                                                                       if not isinstance(v, list)}}}


def format_table(result: dict) -> str:
    """Markdown table of the pooled figures: one row per method and ratio, golden and OpenCV side by
    side at the same ratio."""
    head = ("| method | ratio | descriptors/frame | keypoints/frame (min) | repeat. (chance) | matches | correct "
            "| rate | recall | near / far misses |")
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    ratios = list(next(iter(result["average"].values()))["by_ratio"])
    for r in ratios:
        for m, a in result["average"].items():
            b = a["by_ratio"][r]
            lines.append(f"| {LABELS[m]} | {r} | {a['features_per_frame']:.0f} | {a['keypoints_per_frame']:.0f} "
                         f"({a['min_keypoints']}) | "
                         f"{100 * a['repeatability']:.1f} % ({100 * a['chance']:.0f} %) | {b['matches']} | "
                         f"{b['correct']} | **{100 * b['rate']:.1f} %** | {100 * b['recall']:.1f} % | "
                         f"{b['near_misses']} / {b['far_misses']} |")
    return "\n".join(lines)


def format_groups(result: dict, ratio: str = "0.8", key: str = "per_transform") -> str:
    """Markdown table, one row per transform (or image, ``key="per_image"``): features, repeatability,
    correct matches and rate at ``ratio`` for every method side by side."""
    methods = list(result["average"])
    cols = ["feat/frame", "repeat.", "correct", "rate"]
    lines = [f"| {key[4:]} | " + " | ".join(f"{LABELS[m]} {c}" for m in methods for c in cols) + " |",
             "|---|" + "---:|" * (len(cols) * len(methods))]
    for name, per in result[key].items():
        cells = []
        for m in methods:
            a = per[m]
            b = a["by_ratio"][ratio]
            cells += [f"{a['features_per_frame']:.0f}", f"{100 * a['repeatability']:.1f} %", f"{b['correct']}",
                      f"{100 * b['rate']:.1f} %"]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bench_golden(img: np.ndarray, cfg: SiftConfig = DEFAULT, repeats: int = 5,
                 params: DescriptorParams = DEFAULT_PARAMS) -> dict:
    """Wall time per frame of the golden pipeline + descriptors and of OpenCV SIFT (detect + compute)
    on the same frame in the same run (median of ``repeats``), their ratio, and the descriptor time
    per feature. The ratio is against OpenCV with its default threads (what a user runs); OpenCV
    restricted to one thread, like numpy's golden model, is timed beside it.

    The software stage is timed twice on the same detection in the same loop: the float reference
    (``params`` with ``arithmetic="float"``: ``golden_describe_float_s``, ``descriptor_s_per_feature``) and
    the integer descriptor (``arithmetic="int"``: ``golden_describe_int_s``,
    ``descriptor_int_s_per_feature``), with ``descriptor_int_ratio`` = int / float. "Per feature" is
    per descriptor (a feature with extra orientation peaks has several). The frame totals and
    ``ratio`` use ``params`` as given."""
    img = np.asarray(img, dtype=np.uint8)
    sift = cv2.SIFT_create()
    t_det, t_desc, t_cv, t_cv1 = [], [], [], []
    t_flt, t_int = [], []
    n = n_desc = n_cv = n_flt = n_int = 0
    threads = cv2.getNumThreads()
    p_flt = dataclasses.replace(params, arithmetic="float")
    p_int = dataclasses.replace(params, arithmetic="int")
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        fr = run(img, cfg)
        t1 = time.perf_counter()
        idx, _, _ = descriptors(fr.orimag, fr.features, cfg, params)
        t2 = time.perf_counter()
        kps, _ = sift.detectAndCompute(img, None)
        t3 = time.perf_counter()
        cv2.setNumThreads(1)
        try:
            t4 = time.perf_counter()
            sift.detectAndCompute(img, None)
            t5 = time.perf_counter()
        finally:
            cv2.setNumThreads(threads)
        # The two arithmetics of the software stage, one after the other on the same detection.
        ta = time.perf_counter()
        n_flt = len(descriptors(fr.orimag, fr.features, cfg, p_flt)[0])
        tb = time.perf_counter()
        n_int = len(descriptors(fr.orimag, fr.features, cfg, p_int)[0])
        tc = time.perf_counter()
        t_flt.append(tb - ta)
        t_int.append(tc - tb)
        t_det.append(t1 - t0)
        t_desc.append(t2 - t1)
        t_cv.append(t3 - t2)
        t_cv1.append(t5 - t4)
        n, n_desc, n_cv = len(fr.features), len(idx), len(kps)
    det, desc, cv, cv1 = (float(np.median(t)) for t in (t_det, t_desc, t_cv, t_cv1))
    flt, dint = float(np.median(t_flt)), float(np.median(t_int))
    per_flt = flt / n_flt if n_flt else 0.0
    per_int = dint / n_int if n_int else 0.0
    return {
        "golden_s_per_frame": det + desc, "golden_detect_s": det, "golden_describe_s": desc,
        "opencv_s_per_frame": cv, "ratio": (det + desc) / cv if cv > 0 else float("inf"),
        "opencv_threads": int(threads), "opencv_1thread_s_per_frame": cv1,
        "ratio_1thread": (det + desc) / cv1 if cv1 > 0 else float("inf"),
        "descriptor_s_per_feature": per_flt, "golden_describe_float_s": flt,
        "descriptor_int_s_per_feature": per_int, "golden_describe_int_s": dint,
        "descriptor_int_ratio": per_int / per_flt if per_flt > 0 else float("inf"),
        "golden_descriptors_int": int(n_int),
        "golden_features": int(n), "golden_descriptors": int(n_desc), "opencv_features": int(n_cv),
        "repeats": int(repeats), "size": [int(img.shape[1]), int(img.shape[0])],
    }


def format_bench_golden(r: dict) -> str:
    """:func:`bench_golden`'s result as a table with units: milliseconds per frame, microseconds per
    descriptor, ratios as ``x`` (golden's time over the other's: above 1, golden is slower)."""
    w, h = r["size"]
    threads = r["opencv_threads"]

    def ms(s):
        return f"{1e3 * s:10.2f}", "ms"

    def us(s):
        return f"{1e6 * s:10.2f}", "µs"

    def x(v):
        return (f"{v:10.2f}", "x") if v != float("inf") else (f"{'-':>10}", "")

    rows = [
        ("golden model, per frame", *ms(r["golden_s_per_frame"]), "detection + descriptors"),
        ("  detection", *ms(r["golden_detect_s"]), f"{r['golden_features']} features"),
        ("  descriptors", *ms(r["golden_describe_s"]), f"{r['golden_descriptors']} descriptors"),
        ("OpenCV SIFT, per frame", *ms(r["opencv_s_per_frame"]),
         f"{r['opencv_features']} features, {threads} thread{'s' if threads != 1 else ''}"),
        ("OpenCV SIFT, one thread", *ms(r["opencv_1thread_s_per_frame"]), ""),
        ("golden / OpenCV", *x(r["ratio"]), "per frame"),
        ("golden / OpenCV one thread", *x(r["ratio_1thread"]), "per frame"),
        ("float descriptor", *us(r["descriptor_s_per_feature"]),
         f"per descriptor ({1e3 * r['golden_describe_float_s']:.2f} ms per frame)"),
        ("integer descriptor", *us(r["descriptor_int_s_per_feature"]),
         f"per descriptor ({1e3 * r['golden_describe_int_s']:.2f} ms per frame, "
         f"{r['golden_descriptors_int']} descriptors)"),
        ("integer / float", *x(r["descriptor_int_ratio"]), "per descriptor"),
    ]
    lw = max(len(n) for n, *_ in rows)
    head = f"{'':<{lw}}  {'value':>10} {'unit':<4}  note"
    lines = [f"golden model vs OpenCV SIFT on one {w}x{h} frame, median of {r['repeats']} runs", head,
             "-" * max(len(head), 72)]
    lines += [f"{n:<{lw}}  {v} {u:<4}  {note}".rstrip() for n, v, u, note in rows]
    return "\n".join(lines)
