"""The two classic sweeps, as SPACEs run by :mod:`sim.experiments.explore`: DoG->Kp FIFO depth (Verilator
occupancy, ``spaces/fifo-depth.toml``) and DoG width (golden accuracy, ``spaces/dog-bits.toml``).

The command-line options (``--depths``, ``--bits``, ``--size``, ...) rewrite the SPACE's grid and base;
explore measures the points (Dask, resumable: ``OUT/results.jsonl``) and this module condenses them
into the sweeps' own reports, ``OUT/sweep_*.json`` and the plots of :mod:`sim.plots`.
"""

from __future__ import annotations

import copy

from golden.match import MATCH_RATIO

from ..io import PHOTOS, UserError, write_json
from ..plots import plot_sweep_bits, plot_sweep_fifo
from .evaluate import TRANSFORMS
from .explore import explore, parse_space, read_space
from .tables import pct

__all__ = ["sweep_fifo_depth", "sweep_dog_bits", "fifo_space", "bits_space"]


def _run(space, out, cluster, progress):
    r = explore(space, out, cluster=cluster, progress=progress)
    if r["failed"]:
        label, err = next(iter(r["failed"].items()))
        raise UserError(f"{len(r['failed'])} sweep point(s) failed (rerun to retry); first: {label}: {err}")
    return r


def _toml_base(base) -> dict:
    """``--preset`` / ``--set`` fields as SPACE ``[base]`` values (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in (base or {}).items()}


def fifo_space(w: int, h: int, depths: list, frames: int | None = None, pixel_hz: float | None = None,
               base: dict | None = None):
    """``spaces/fifo-depth.toml`` with ``depths`` as its grid, at ``w`` x ``h`` (and ``pixel_hz``), on top of
    the configuration fields ``base``."""
    doc, origin = read_space("fifo-depth")
    doc = copy.deepcopy(doc)
    doc["grid"] = {"fifo_depths": [list(d) for d in dict.fromkeys(tuple(d) for d in depths)]}
    doc["base"] = {**doc.get("base", {}), **_toml_base(base), "width": w, "height": h}
    if pixel_hz:
        doc["base"]["pixel_hz"] = float(pixel_hz)
    return parse_space(doc, origin, frames=frames)


def sweep_fifo_depth(out, w: int, h: int, depths: list, frames: int | None = None, pixel_hz: float | None = None,
                     cluster=None, progress: bool = True, base: dict | None = None) -> dict:
    """Occupancy and drops of the DoG->Kp FIFOs at each depth triple of ``depths`` (Verilator), over the
    five photographs, uniform noise, brick.png and a checkerboard (cycled to ``frames`` frames), all in
    one back-to-back simulation per point; writes ``sweep_fifo_depth.json`` and ``.png`` into ``out``
    (beside explore's results.jsonl) and returns the result."""
    space = fifo_space(w, h, depths, frames, pixel_hz, base)
    base = space.points[0].cfg
    r = _run(space, out, cluster, progress)
    pts = []
    for row in r["rows"]:
        c = row["cycles"]
        pts.append({"depths": row["config"]["fifo_depths"], "max_occupancy": c["fifo_max"],
                    "max_occupancy_since_reset": c["fifo_max_since_reset"], "dropped": c["fifo_dropped"],
                    "overflow": c["fifo_overflow"],
                    "per_frame": [{"image": f["image"], "max_occupancy": f["max_occupancy"], "dropped": f["dropped"]}
                                  for f in c["per_frame"]]})
        print(f"depths {pts[-1]['depths']}: max occupancy {c['fifo_max']}, dropped {c['fifo_dropped']}")
    order = [f["image"] for f in pts[0]["per_frame"]]
    # Worst-case image: the one with the largest need among the points that did not overflow
    clean = [p for p in pts if not any(p["overflow"])] or pts
    ref = max(clean, key=lambda p: sum(p["depths"]))
    per_image = {}
    for f in ref["per_frame"]:
        cur = per_image.setdefault(f["image"], [0] * base.octaves)
        per_image[f["image"]] = [max(a, b) for a, b in zip(cur, f["max_occupancy"])]
    worst = max(per_image, key=lambda k: (sum(per_image[k]), per_image[k]))
    photo_need = [max(per_image[k][o] for k in per_image if k in PHOTOS) if any(k in PHOTOS for k in per_image)
                  else 0 for o in range(base.octaves)]
    all_need = [max(v[o] for v in per_image.values()) for o in range(base.octaves)]
    res = {"size": f"{w}x{h}", "frames": order, "points": pts, "per_image_need": per_image, "all_need": all_need,
           "worst_image": worst, "worst_need": per_image[worst], "photo_need": photo_need,
           "reference_depths": ref["depths"], "reference_overflowed": any(ref["overflow"]),
           "pixel_hz": base.pixel_clock_hz, "kp_hz": base.kp_hz}
    msg = (f"worst-case image {worst}: needs {per_image[worst]} words per octave "
           f"(photographs: {photo_need}; all {len(per_image)} images: {all_need}) at depths {ref['depths']}"
           + (" (that point overflowed too: a lower bound)" if res["reference_overflowed"] else ""))
    res["statement"] = msg
    print(msg)
    write_json(str(out / "sweep_fifo_depth.json"), res)
    plot_sweep_fifo(out / "sweep_fifo_depth.png", pts, order, (w, h), base.octaves, worst, per_image[worst])
    return res


def bits_space(w: int, h: int, bits: list, quick: bool = False, ratio: float = MATCH_RATIO, base: dict | None = None):
    """``spaces/dog-bits.toml`` with one point per ``(bits, signed)`` of ``bits``, at ``w`` x ``h``, on top
    of the configuration fields ``base``."""
    doc, origin = read_space("dog-bits")
    doc = copy.deepcopy(doc)
    doc.pop("grid", None)
    doc["point"] = [{"label": f"{'s' if s else ''}{b}", "dog_bits": b, "dog_signed": s}
                    for b, s in dict.fromkeys(bits)]
    doc["base"] = {**doc.get("base", {}), **_toml_base(base), "width": w, "height": h}
    doc.setdefault("accuracy", {})["ratios"] = sorted({float(ratio), 0.8})
    return parse_space(doc, origin, quick=quick)


def sweep_dog_bits(out, w: int, h: int, bits: list, quick: bool = False, ratio: float = MATCH_RATIO,
                   cluster=None, progress: bool = True, base: dict | None = None) -> dict:
    """Features and correct-match rate (golden) for each DoG width ``(bits, signed)`` of ``bits``;
    writes ``sweep_dog_bits.json`` and ``.png`` into ``out`` and returns the result."""
    space = bits_space(w, h, bits, quick, ratio, base)
    r = _run(space, out, cluster, progress)
    key = f"{float(ratio):g}"
    pts = []
    for row, pt in zip(r["rows"], space.points):
        g = row["accuracy"][key]
        cfg = pt.cfg
        pts.append({"dog": pt.label, "bits": cfg.dog_bits, "signed": cfg.dog_signed,
                    "features_per_frame": g["features_per_frame"], "matches": g["matches"],
                    "correct": g["correct"], "false": g["matches"] - g["correct"], "correct_rate": g["correct_rate"],
                    "repeatability": g["repeatability"]})
        print(f"DoG {pt.label}: {g['features_per_frame']:.0f} features/frame, {g['matches']} matches, "
              f"{pct(g['correct_rate'])} correct")
    trs = list(space.accuracy["transforms"])
    res = {"size": f"{w}x{h}", "images": space.accuracy["images"], "transforms": trs, "ratio": ratio, "points": pts,
           "transforms_def": {t: TRANSFORMS[t] for t in trs}}
    write_json(str(out / "sweep_dog_bits.json"), res)
    plot_sweep_bits(out / "sweep_dog_bits.png", pts, len(res["images"]), len(trs))
    return res
