"""``siftrtl reproduce`` and ``siftrtl sweep``: the paper's tables and figures from one command.

``reproduce`` measures, in one run, everything the paper reports about the architecture and puts it
beside the paper's figures (``report.md``, ``report.json`` and PNG plots in ``--out``):

* Table I: each block's required parallelism (real-time throughput x operations per result / clock,
  the formulas of IV-B1, computed from the configuration) and what the design achieves, measured in
  cycle simulation (Kp cycles per DoG word class from the simulated counters, OriMag cycles per pixel
  and per frame, the DoG frame period in pixel clocks);
* the DoG->Kp FIFO maxima per octave over the five photographs (paper 11 / 28 / 50) and their plot;
* Kp cycles per DoG word class (paper 4 / 9 / 44-132) and CORDIC cycles per pixel (paper 21);
* accuracy: correct-match rate of the pipeline on warped photograph pairs beside OpenCV SIFT
  (:func:`sim.evaluate.evaluate`), a match plot (Fig. 11), octave 0's DoG images (Fig. 10), and a
  Verilator run of the A images checked bit for bit against the golden model used for accuracy;
* Fig. 5 (unsigned 5-bit vs signed 9-bit DoG) and a subset of Fig. 2 (refinement, stability checks,
  orientation scale);
* throughput at 320x240 and 640x480 from cycle simulation, and the FIFOs' behaviour at 640x480.

``sweep fifo-depth`` and ``sweep dog-bits`` run one point per process (``--workers``).
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from golden.config import SiftConfig
from golden.match import MATCH_RATIO

from .io import PHOTOS, UserError, bundled, check_writable, write_json

__all__ = ["add_parsers", "cmd_reproduce", "cmd_sweep", "PAPER", "table1", "worst_case_frames"]


#: The paper's figures (Bonato et al. 2008), for the side-by-side tables.
PAPER = {
    "fifo_max_occupancy": [11, 28, 50],
    "kp_cycles": {"border": 4, "noncandidate": 9, "stability_min": 44, "stability_max": 132},
    "cordic_cycles_per_pixel": 21,
    "correct_match_rate": 0.9574,
    "features_matches": {"features": 630, "matches": 135},
    "frame_time_ms": {"320x240": 33.0},
    "fps": {"320x240": 30.0},
    "clocks_hz": {"dog": 50e6, "orimag": 100e6, "kp": 50e6, "nios": 100e6},
    "table1": {
        "gaussian": {"throughput": 18.1e6, "ops": 28, "clock": 50e6, "required": 10.1},
        "dog": {"throughput": 15.1e6, "ops": 1, "clock": 50e6, "required": 1.0},
        "orimag": {"throughput": 6e6, "ops": 30, "clock": 100e6, "required": 1.8, "achieved": 1.42},
        "kp_detect": {"throughput": 9.1e6, "ops": 26, "clock": 50e6, "required": 4.73, "achieved": 8.69},
        "kp_stability": {"throughput": 23e3, "ops": 367, "clock": 50e6, "required": 2.0, "achieved": 2.78},
        "software": {"throughput": 1.1e3, "ops": 10e3, "clock": 100e6, "cycles_per_op": 9.1},
    },
}

GAUSS_OPS, DOG_OPS, KP_DETECT_OPS, KP_STABILITY_OPS, SOFTWARE_OPS = 28, 1, 26, 367, 10_000
KEYPOINT_FRACTION, FEATURE_FRACTION = 0.01, 0.05


# ---------------------------------------------------------------- inputs
def photo(name: str, w: int, h: int) -> np.ndarray:
    return bundled(name, (w, h))


def worst_case_frames(w: int, h: int, seed: int = 0) -> dict:
    """Dense-texture inputs: uniform noise, sim/data/brick.png and a checkerboard of 4-pixel squares."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    return {"noise": rng.integers(0, 256, (h, w), dtype=np.uint8),
            "brick": photo("brick", w, h),
            "checker": np.where(((xx // 4) + (yy // 4)) % 2 == 0, 32, 224).astype(np.uint8)}


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--size takes WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def _config(**kw) -> SiftConfig:
    from golden.config import ConfigError
    try:
        return SiftConfig(**kw)
    except ConfigError as e:
        raise UserError(f"bad configuration: {e}") from None


def _run(frames, cfg):
    from .system import run_frames
    try:
        run = run_frames(frames, cfg, backend="verilator")
    except Exception as e:
        from .verilator import VerilatorBuildError, VerilatorNotFound
        if isinstance(e, (VerilatorNotFound, VerilatorBuildError)):
            raise UserError(f"verilator: {str(e).splitlines()[0]}") from None
        raise
    if run.stop_reason != "done":
        raise UserError(f"simulation stopped early ({run.stop_reason})")
    return run


# ---------------------------------------------------------------- Table I
def kp_measured(status: dict) -> dict:
    """Kp cycles per DoG word class from the simulated counters (``hdl.top.KP_STATUS``)."""
    from hdl.kp import KP_CYCLES
    div = lambda a, b: a / b if b else None
    full = status["words_noncand"] - status["words_quick"]
    words = status["words_border"] + status["words_noncand"] + status["words_cand"]
    cycles = status["cycles_border"] + status["cycles_noncand"] + status["cycles_cand"]
    return {
        "border": div(status["cycles_border"], status["words_border"]),
        "noncandidate": div(status["cycles_noncand"], status["words_noncand"]),
        "noncandidate_quick": KP_CYCLES["quick"],
        "noncandidate_tested": div(status["cycles_noncand"] - KP_CYCLES["quick"] * status["words_quick"], full),
        "candidate_word": div(status["cycles_cand"], status["words_cand"]),
        "candidate_word_min": status.get("cand_cycles_min"),
        "candidate_word_max": status.get("cand_cycles_max"),
        "stability_min": status["check_cycles_min"],
        "stability_max": status["check_cycles_max"],
        "stability_max_design": KP_CYCLES["check_max"],
        "words": words, "cycles": cycles, "cycles_per_word": div(cycles, words),
        "counters": dict(status),
    }


def table1(cfg: SiftConfig, kp: dict, dog_period: float, sw_s_per_feature: float | None) -> list[dict]:
    """Rows of Table I: required gain (IV-B1 formula) and achieved gain / measured figure per block."""
    from hdl.cordic import cordic_cycles_per_pixel
    from hdl.orimag import orimag_budget

    P = sum(cfg.octave_size(o)[0] * cfg.octave_size(o)[1] for o in range(cfg.octaves))
    w0, h0 = cfg.octave_size(0)
    fps, pix = cfg.fps, cfg.pixel_clock_hz
    rows = []

    def row(block, throughput, ops, clock, clock_name, achieved, measured, paper):
        rows.append({"block": block, "throughput": throughput, "ops": ops, "clock_hz": clock, "clock": clock_name,
                     "required_gain": throughput * ops / clock, "achieved_gain": achieved, "measured": measured,
                     "paper": paper})

    pt = PAPER["table1"]
    n_g, n_d = cfg.octaves * cfg.scales, cfg.octaves * cfg.dog_count
    # DoG block: one pixel per pixel clock per filter; all filters of all octaves work at once.
    row("Gaussian filter", cfg.scales * P * fps, GAUSS_OPS, pix, "pixel",
        n_g * GAUSS_OPS,
        f"{n_g} filters x {GAUSS_OPS} ops per pixel clock; frame period {dog_period:,.0f} pixel clocks for "
        f"{w0 * h0:,} pixels ({dog_period / (w0 * h0):.3f}/pixel)", pt["gaussian"]["required"])
    row("DoG", cfg.dog_count * P * fps, DOG_OPS, pix, "pixel", n_d * DOG_OPS,
        f"{n_d} subtractors, combinational, 1 result per pixel clock each", pt["dog"]["required"])
    cpp = cordic_cycles_per_pixel(cfg)
    bud = orimag_budget(cfg)
    row("OriMag", P * fps, 6 * cfg.cordic_iterations, cfg.orimag_hz, "orimag",
        len(bud) * bud[0]["achieved_gain"],
        "; ".join(f"{b['module']} (octaves {','.join(map(str, b['octaves']))}): {b['cycles_per_pixel']} cycles/pixel, "
                  f"{b['cycles_needed']:,} of {b['cycles_available']:,.0f} cycles/frame ({100 * b['utilisation']:.0f} %)"
                  for b in bud) + f"; {len(bud)} x {bud[0]['achieved_gain']:.2f}", pt["orimag"]["required"])
    nc = kp["noncandidate"] or float("nan")
    row("Kp keypoint detection", P * cfg.intervals * fps, KP_DETECT_OPS, cfg.kp_hz, "kp",
        cfg.intervals * KP_DETECT_OPS / nc,
        f"non-candidate word ({cfg.intervals} scales x {KP_DETECT_OPS} ops): {nc:.2f} cycles on average "
        f"({kp['noncandidate_quick']} quick, {kp['noncandidate_tested'] or 0:.0f} tested); border "
        f"{kp['border'] or 0:.0f}", pt["kp_detect"]["required"])
    smax = kp["stability_max"] or kp["stability_max_design"]
    row("Kp stability", KEYPOINT_FRACTION * w0 * h0 * fps, KP_STABILITY_OPS, cfg.kp_hz, "kp",
        KP_STABILITY_OPS / smax,
        f"one candidate scale: {kp['stability_min']}-{kp['stability_max']} cycles measured "
        f"(design worst case {kp['stability_max_design']}); candidate word {kp['candidate_word'] or 0:.1f} on average",
        pt["kp_stability"]["required"])
    sw_thr = FEATURE_FRACTION * KEYPOINT_FRACTION * w0 * h0 * fps
    row("software (descriptor)", sw_thr, SOFTWARE_OPS, PAPER["clocks_hz"]["nios"], "NIOS II (paper)",
        None,
        (f"host Python: {1e3 * sw_s_per_feature:.2f} ms per feature (paper NIOS II 11.7 ms)"
         if sw_s_per_feature else "not measured"), None)
    rows[-1]["cycles_per_op"] = PAPER["clocks_hz"]["nios"] / (sw_thr * SOFTWARE_OPS)
    return rows


def _fmt_si(v):
    for s, f in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(v) >= f:
            return f"{v / f:.3g}{s}"
    return f"{v:.3g}"


# ---------------------------------------------------------------- worker tasks (top level: picklable)
def _eval_task(task):
    from .evaluate import evaluate
    name, cfg, images, transforms, ratio = task
    t0 = time.perf_counter()
    res = evaluate(images=images, transforms=transforms, cfg=cfg, ratio=ratio, progress=False)
    return name, res, time.perf_counter() - t0


def _fifo_task(task):
    depths, size, frames, names, kp_hz, pixel_hz = task
    w, h = size
    cfg = _config(width=w, height=h, fifo_depths=tuple(depths), kp_hz=kp_hz, pixel_hz=pixel_hz)
    run = _run(frames, cfg)
    return {"depths": list(depths), "max_occupancy": [max(f[o] for f in run.fifo_max) for o in range(cfg.octaves)],
            "max_occupancy_since_reset": run.fifo_max_total,
            "dropped": run.fifo_dropped, "overflow": run.fifo_overflow,
            "per_frame": [{"image": names[k], "max_occupancy": run.fifo_max[k], "dropped": run.fifo_drop[k]}
                          for k in range(len(frames))],
            "build_s": run.build_s, "wall_s": run.wall_s}


def _pool_map(fn, tasks, workers):
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield fn(t)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as ex:
        yield from ex.map(fn, tasks)


# ---------------------------------------------------------------- plots
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_dogs(path, dogs0, cfg, scales=(0, 1, 2)):
    """Octave 0's DoG images like Fig. 10: zero (black) shown white, larger values darker."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(scales), figsize=(3.3 * len(scales), 2.8), dpi=100)
    for ax, s in zip(np.atleast_1d(axes), scales):
        d = np.abs(dogs0[s].astype(np.int32))
        ax.imshow(d, cmap="gray_r", vmin=0, vmax=max(1, int(np.percentile(d, 99.5))))
        ax.set_title(f"D{s} (octave 0)", fontsize=8)
        ax.set_axis_off()
    fig.suptitle(f"DoG images, {cfg.dog_bits}-bit {'signed' if cfg.dog_signed else 'unsigned'} "
                 "(black pixels shown white, as Fig. 10)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_bars(path, labels, series: dict, title, ylabel="", ylim=None):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(labels) + 2), 3.2), dpi=100)
    n = len(series)
    x = np.arange(len(labels))
    for k, (name, vals) in enumerate(series.items()):
        ax.bar(x + (k - (n - 1) / 2) * 0.8 / n, [v if v is not None else 0 for v in vals], 0.8 / n, label=name)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=7, rotation=20)
    ax.set_ylabel(ylabel)
    if ylim:
        ax.set_ylim(*ylim)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ---------------------------------------------------------------- reproduce
def _out_dir(path) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {path}: cannot create directory ({e.strerror or e})") from None
    if not out.is_dir():
        raise UserError(f"--out {path}: not a directory")
    check_writable(str(out / "report.json"))
    return out


def _workers(n):
    if n is None or n < 1:
        raise UserError(f"--workers must be >= 1, got {n}")
    return n


def _pct(v):
    return "n/a" if v is None else f"{100 * v:.1f} %"


def cmd_reproduce(args):
    from tqdm import tqdm

    from golden.descriptor import describe
    from golden.match import correct_matches, match
    from golden.pipeline import run as golden_run
    from hdl.cordic import cordic_cycles_per_pixel
    from hdl.dog import frame_cycles as dog_frame_cycles
    from hdl.orimag import orimag_budget

    from .evaluate import TRANSFORMS, golden_features, transform_pair
    from .report import plot_fifo, plot_matches
    from .system import compare

    workers = _workers(args.workers)
    out = _out_dir(args.out)
    quick = bool(args.quick)
    t_start = time.perf_counter()
    full = SiftConfig()
    if quick:
        # 64x48 frames at the 320x240 pixel clock: the Kp has as many cycles per pixel as at full size.
        fcfg = SiftConfig(width=64, height=48).replace(pixel_hz=full.pixel_clock_hz)
        acc_images, acc_transforms = PHOTOS[:2], ["rot30", "scale0.8"]
        abl_images, abl_transforms = acc_images, acc_transforms
    else:
        fcfg = full
        acc_images, acc_transforms = PHOTOS, list(TRANSFORMS)
        abl_images, abl_transforms = PHOTOS, ["rot30", "scale0.8", "rot30+scale0.8"]
    steps = ["FIFO / Kp / golden check (Verilator, 5 photographs)", "throughput 320x240",
             "throughput 640x480", "accuracy and Fig. 5 / Fig. 2 (golden vs OpenCV)", "figures", "report"]
    bar = tqdm(total=len(steps), desc="reproduce", unit="step", disable=getattr(args, "quiet", False))
    timings = {}

    def step(k):
        bar.set_postfix_str(steps[k][:40])

    def done(k, t0):
        timings[steps[k]] = round(time.perf_counter() - t0, 1)
        bar.update(1)

    # 1. five photographs through the RTL: FIFO maxima, Kp counters, equality with golden
    step(0)
    t0 = time.perf_counter()
    frames = [photo(n, fcfg.width, fcfg.height) for n in PHOTOS]
    run5 = _run(frames, fcfg)
    gold5 = [golden_run(f, fcfg) for f in frames]
    checks = compare(run5, gold5)
    fifo_max = [max(fr[o] for fr in run5.fifo_max) for o in range(fcfg.octaves)]
    plot_fifo(out / "fifo.png", run5, fcfg.fifo_depths)
    kp = kp_measured(run5.kp_status)
    done(0, t0)

    # 2. throughput at 320x240: frame period measured over back-to-back frames at the needed pixel clock
    step(1)
    t0 = time.perf_counter()
    throughput = {}

    def measure(cfg, names, label):
        need = float(math.ceil(dog_frame_cycles(cfg) * cfg.fps))
        c = cfg.replace(pixel_hz=need)
        fr = [photo(n, c.width, c.height) for n in names]
        r = _run(fr, c)
        throughput[label] = {
            "width": c.width, "height": c.height, "frame_cycles": r.frame_cycles,
            "frame_cycles_formula": dog_frame_cycles(c), "pixel_hz": c.pixel_clock_hz, "kp_hz": c.kp_hz,
            "orimag_hz": c.orimag_hz, "fps": r.fps, "frame_ms": 1e3 / r.fps if r.fps else None,
            "fps_at_default_pixel_clock": (c.width * c.height * c.fps) / r.frame_cycles,
            "fifo_depths": list(c.fifo_depths), "fifo_max_occupancy": r.fifo_max_total,
            "fifo_overflow": r.fifo_overflow, "fifo_dropped": r.fifo_dropped,
            "orimag_fits": all(b["fits"] for b in orimag_budget(c)),
            "clocks_le_100mhz": max(c.clocks.values()) <= 100e6, "frames": len(fr),
        }
        t = throughput[label]
        t["fps_ge_30_no_overflow"] = bool(t["fps"] >= 30.0 - 1e-9 and not any(t["fifo_overflow"]))
        t["realtime"] = bool(t["fps"] >= 30.0 - 1e-9 and t["clocks_le_100mhz"] and not any(t["fifo_overflow"])
                             and t["orimag_fits"])
        return t

    measure(full, PHOTOS[:2], "320x240")
    done(1, t0)

    # 3. 640x480 (FIFOs doubled): first at the configured Kp/OriMag clocks; if OriMag's budget does not
    # fit (it then back-pressures the camera stream), again with OriMag at the clock its budget needs;
    # there, the lowest Kp clock (of 50/75/100/150 MHz) at which no FIFO overflows.
    step(2)
    t0 = time.perf_counter()
    if not quick:
        big = SiftConfig(width=640, height=480, fifo_depths=(256, 512, 1024))
        measure(big, PHOTOS[:2], "640x480")
        need_om = max(b["cycles_needed"] for b in orimag_budget(big)) * big.fps
        om_hz = big.orimag_hz if need_om <= big.orimag_hz else float(math.ceil(need_om / 10e6) * 10e6)
        kp_search = []
        for kp_hz in (50e6, 75e6, 100e6, 150e6):
            if om_hz == big.orimag_hz and kp_hz == big.kp_hz:
                t = throughput["640x480"]
            else:
                t = measure(big.replace(kp_hz=kp_hz, orimag_hz=om_hz), PHOTOS[:2], "640x480 needed clocks")
            kp_search.append({"kp_hz": kp_hz, "orimag_hz": om_hz, "fps": t["fps"],
                              "fifo_max_occupancy": t["fifo_max_occupancy"],
                              "dropped": t["fifo_dropped"], "overflow": t["fifo_overflow"]})
            if not any(t["fifo_overflow"]):
                break
        throughput["640x480"]["orimag_hz_needed"] = need_om
        throughput["640x480"]["kp_clock_search"] = kp_search
    done(2, t0)

    # 4. accuracy (golden model; RTL == golden checked in step 1), Fig. 5, Fig. 2 subset
    step(3)
    t0 = time.perf_counter()
    variants = [("default 5-bit unsigned, ratio 0.6", full, acc_images, acc_transforms, MATCH_RATIO),
                ("default 5-bit unsigned, ratio 0.8", full, acc_images, acc_transforms, 0.8)]
    abl = [("fig5: 5-bit unsigned", full),
           ("fig5: 9-bit signed", full.replace(dog_signed=True, dog_bits=9)),
           ("fig2: refinement off", full.replace(refine=False)),
           ("fig2: contrast+edge off", full.replace(stability=False))]
    abl += [(f"fig2: orientation from G{s}", full.replace(orimag_scale=s)) for s in (0, 1, 3, 4)
            if s != full.orimag_scale]
    variants += [(n, c, abl_images, abl_transforms, MATCH_RATIO) for n, c in abl]
    acc = {}
    for name, res, secs in _pool_map(_eval_task, variants, workers):
        acc[name] = res
    done(3, t0)

    # 5. figures: Fig. 11 (matches of one pair), Fig. 10 (DoG images)
    step(4)
    t0 = time.perf_counter()
    a = photo("coffee", full.width, full.height)
    B, H = transform_pair(a, *TRANSFORMS["rot30+scale0.8"])
    pa, da = golden_features(a, full)
    pb, db = golden_features(B, full)
    idx = match(da, db, MATCH_RATIO)
    ok = correct_matches(pa[idx[:, 0]], pb[idx[:, 1]], H, 3.0) if len(idx) else np.zeros(0, bool)
    pairs = [[float(pa[i][0]), float(pa[i][1]), float(pb[j][0]), float(pb[j][1])] for i, j in idx]
    plot_matches(out / "matches.png", a, B, pairs, ok,
                 title=f"coffee, rot30+scale0.8: {len(pairs)} matches, {int(ok.sum())} correct (ratio {MATCH_RATIO})")
    ga = golden_run(a, full)
    plot_dogs(out / "dog_octave0.png", ga.dogs[0], full)
    ga9 = golden_run(a, full.replace(dog_signed=True, dog_bits=9))
    plot_dogs(out / "dog_octave0_signed9.png", ga9.dogs[0], full.replace(dog_signed=True, dog_bits=9))
    t_sw = time.perf_counter()
    describe(ga.orimag, ga.features, full)
    sw_per_feature = (time.perf_counter() - t_sw) / max(1, len(ga.features))
    labels = [n for n, *_ in variants[2:]]
    plot_bars(out / "ablations.png", [n.replace("fig5: ", "").replace("fig2: ", "") for n in labels],
              {"golden correct-match rate": [acc[n]["average"]["golden"]["correct_rate"] for n in labels]},
              "Fig. 5 / Fig. 2 subset: correct-match rate (golden model)", "rate", (0, 1))
    done(4, t0)

    # 6. report
    step(5)
    rows = table1(full, kp, throughput["320x240"]["frame_cycles"], sw_per_feature)
    avg = lambda n, m: acc[n]["average"][m]
    n06, n08 = variants[0][0], variants[1][0]
    report = {
        "quick": quick,
        "frame_size_fifo": f"{fcfg.width}x{fcfg.height}",
        "fifo_depths": list(fcfg.fifo_depths),
        "fifo_max_occupancy": fifo_max,
        "fifo_max_per_frame": {PHOTOS[k]: run5.fifo_max[k] for k in range(len(PHOTOS))},
        "fifo_dropped": run5.fifo_dropped,
        "kp_cycles": {k: kp[k] for k in ("border", "noncandidate", "noncandidate_quick", "noncandidate_tested",
                                         "candidate_word", "candidate_word_min", "candidate_word_max", "stability_min", "stability_max",
                                         "stability_max_design", "cycles_per_word")},
        "kp_counters": kp["counters"],
        "cordic_cycles_per_pixel": cordic_cycles_per_pixel(full),
        "orimag_budget": orimag_budget(full),
        "rtl_equals_golden": {PHOTOS[k]: checks[k]["matches_golden"] for k in range(len(PHOTOS))},
        "rtl_equals_golden_all": all(c["matches_golden"] for c in checks),
        "correct_match_rate": {"0.6": avg(n06, "golden")["correct_rate"], "0.8": avg(n08, "golden")["correct_rate"]},
        "opencv_correct_match_rate": {"0.6": avg(n06, "opencv")["correct_rate"],
                                      "0.8": avg(n08, "opencv")["correct_rate"]},
        "accuracy": {n: {"images": list(imgs), "transforms": list(trs), "ratio": r,
                         "golden": acc[n]["average"]["golden"], "opencv": acc[n]["average"]["opencv"],
                         "per_transform": acc[n]["per_transform"]}
                     for n, _, imgs, trs, r in variants},
        "fig11_pair": {"image": "coffee", "transform": "rot30+scale0.8", "matches": len(pairs),
                       "correct": int(ok.sum())},
        "fps": {k.replace(" ", "_"): v["fps"] for k, v in throughput.items()} | ({"640x480": None} if quick else {}),
        "throughput": throughput,
        "table1": rows,
        "paper": PAPER,
        "timings_s": timings,
        "config": full.summary(),
    }
    report["wall_s"] = round(time.perf_counter() - t_start, 1)
    write_json(str(out / "report.json"), report)
    (out / "report.md").write_text(_markdown(report))
    bar.update(1)
    bar.close()
    print(f"wrote {out / 'report.md'}, {out / 'report.json'} and plots in {report['wall_s']:.0f} s")
    print(f"FIFO max {fifo_max} (paper 11/28/50); Kp border {kp['border']}, non-candidate "
          f"{kp['noncandidate'] and round(kp['noncandidate'], 2)}, stability {kp['stability_min']}-{kp['stability_max']}; "
          f"rate {_pct(report['correct_match_rate']['0.6'])} (OpenCV {_pct(report['opencv_correct_match_rate']['0.6'])}); "
          f"fps {report['fps']}; RTL == golden: {report['rtl_equals_golden_all']}")
    return 0 if report["rtl_equals_golden_all"] else 1


def _dropped(v) -> str:
    """Dropped-word counters saturate at 16 bits."""
    return "[" + ", ".join(f">={x}" if x >= 0xFFFF else str(x) for x in v) + "]"


def _markdown(r: dict) -> str:
    """report.md from the report dict (also from a report.json read back)."""
    P = r["paper"]
    variants = [(n,) for n in r["accuracy"]]
    L = [f"# siftrtl reproduction of Bonato et al. 2008{' (QUICK RUN: small inputs, not the paper numbers)' if r['quick'] else ''}",
         "", f"Generated by `siftrtl reproduce{' --quick' if r['quick'] else ''}` in {r['wall_s']:.0f} s. "
         f"FIFO / Kp figures from one Verilator run of the five photographs at {r['frame_size_fifo']}; "
         f"RTL equals the golden model on all of them: **{r['rtl_equals_golden_all']}** "
         f"({', '.join(f'{k}: {v}' for k, v in r['rtl_equals_golden'].items())}).", ""]
    k, pk = r["kp_cycles"], P["kp_cycles"]
    L += ["## Side by side", "", "| quantity | paper | this design (measured) |", "|---|---:|---:|",
          f"| FIFO max occupancy, octave 0/1/2 (5 frames) | {' / '.join(map(str, P['fifo_max_occupancy']))} | "
          f"{' / '.join(map(str, r['fifo_max_occupancy']))} (depths {' / '.join(map(str, r['fifo_depths']))}) |",
          f"| Kp cycles, border word | {pk['border']} | {k['border']:.0f} |" if k["border"] is not None else None,
          f"| Kp cycles, non-candidate word | {pk['noncandidate']} | {k['noncandidate']:.2f} average "
          f"({k['noncandidate_quick']} quick / {k['noncandidate_tested']:.0f} tested) |" if k["noncandidate"] else None,
          f"| Kp cycles, stability check (one candidate) | {pk['stability_min']}-{pk['stability_max']} | "
          f"{k['stability_min']}-{k['stability_max']} (design max {k['stability_max_design']}) |",
          f"| CORDIC cycles per pixel | {P['cordic_cycles_per_pixel']} | {r['cordic_cycles_per_pixel']} "
          f"(`hdl.cordic.cordic_cycles_per_pixel`, as `Cordic.cycles_per_pixel`; cycle-measured by tests/test_hdl_cordic.py) |",
          f"| correct-match rate, ratio 0.6 (golden = RTL) | {100 * P['correct_match_rate']:.2f} % | "
          f"{_pct(r['correct_match_rate']['0.6'])} (OpenCV {_pct(r['opencv_correct_match_rate']['0.6'])}) |",
          f"| correct-match rate, ratio 0.8 | - | {_pct(r['correct_match_rate']['0.8'])} "
          f"(OpenCV {_pct(r['opencv_correct_match_rate']['0.8'])}) |"]
    for size, t in r["throughput"].items():
        pf = P["fps"].get(size)
        L.append(f"| frame time / rate {size} | {'33 ms / 30 fps' if pf else '-'} | {t['frame_ms']:.2f} ms / "
                 f"{t['fps']:.2f} fps (pixel {t['pixel_hz'] / 1e6:.3f} MHz, Kp {t['kp_hz'] / 1e6:.0f} MHz, "
                 f"OriMag {t['orimag_hz'] / 1e6:.0f} MHz) |")
    L = [x for x in L if x is not None] + [""]
    L += ["## Table I: required vs achieved parallelism", "",
          "Required gain = real-time throughput x operations per result / clock (IV-B1). The DoG block of this "
          "design runs at the pixel clock (one pixel per clock per filter, all filters at once) where the paper "
          "assumed 50 MHz; the paper's figure at 50 MHz is given beside it.", "",
          "| block | throughput (/s) | ops/result | clock | required gain | paper required | achieved gain | measured |",
          "|---|---:|---:|---|---:|---:|---:|---|"]
    for row in r["table1"]:
        req = row["required_gain"]
        if row["block"] == "software (descriptor)":
            req_s = f"{row['cycles_per_op']:.1f} cycles/op"
        else:
            req_s = f"{req:.2f}x"
        ach = "-" if row["achieved_gain"] is None else f"{row['achieved_gain']:.2f}x"
        pap = "9.1 cycles/op" if row["paper"] is None and row["block"].startswith("software") else (
            "-" if row["paper"] is None else f"{row['paper']}x")
        extra = ""
        if row["clock"] == "pixel":
            extra = f" (at 50 MHz: {row['throughput'] * row['ops'] / 50e6:.2f}x)"
        L.append(f"| {row['block']} | {_fmt_si(row['throughput'])} | {row['ops']} | {row['clock']} "
                 f"{row['clock_hz'] / 1e6:.3g} MHz | {req_s}{extra} | {pap} | {ach} | {row['measured']} |")
    L += ["", "## DoG->Kp FIFOs (five photographs)", "", "![FIFO occupancy](fifo.png)", "",
          "| frame | octave 0 | octave 1 | octave 2 |", "|---|---:|---:|---:|"]
    for name, m in r["fifo_max_per_frame"].items():
        L.append(f"| {name} | " + " | ".join(map(str, m)) + " |")
    L.append(f"| **max** (paper 11 / 28 / 50) | " + " | ".join(f"**{v}**" for v in r["fifo_max_occupancy"]) + " |")
    L += [f"", f"Words dropped: {r['fifo_dropped']}.", "",
          "## Accuracy (golden model, equal to the RTL bit for bit)", "",
          "| experiment | pairs | golden feat/frame | golden matches | golden correct | golden rate | OpenCV feat/frame | OpenCV rate |",
          "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n, *_ in variants:
        g, o = r["accuracy"][n]["golden"], r["accuracy"][n]["opencv"]
        L.append(f"| {n} | {g['pairs']} | {g['features_per_frame']:.0f} | {g['matches']} | {g['correct']} | "
                 f"{_pct(g['correct_rate'])} | {o['features_per_frame']:.0f} | {_pct(o['correct_rate'])} |")
    a0 = r["accuracy"][variants[0][0]]
    L += ["", f"Accuracy pairs: images {', '.join(a0['images'])} x transforms {', '.join(a0['transforms'])}; "
          f"Fig. 5 / Fig. 2 rows: images {', '.join(r['accuracy'][variants[2][0]]['images'])} x transforms "
          f"{', '.join(r['accuracy'][variants[2][0]]['transforms'])}. Paper: 630 features, 135 matches, 95.74 % correct "
          f"over 30 camera pairs. Fig. 5 in the paper: signed 9-bit DoG roughly doubles the features, with similar "
          f"correct/false proportions.", "",
          f"![matches](matches.png) ![DoG octave 0](dog_octave0.png) ![ablations](ablations.png)", "",
          f"Fig. 11 pair (coffee, rot30+scale0.8): {r['fig11_pair']['matches']} matches, "
          f"{r['fig11_pair']['correct']} correct.", "", "## Throughput", ""]
    for size, t in r["throughput"].items():
        L.append(f"* {size}: frame period {t['frame_cycles']:,.0f} pixel clocks (formula {t['frame_cycles_formula']:,}), "
                 f"pixel clock {t['pixel_hz'] / 1e6:.3f} MHz -> {t['frame_ms']:.2f} ms, {t['fps']:.2f} frames/s "
                 f"({t['fps_at_default_pixel_clock']:.2f} at width*height*30 = {t['width'] * t['height'] * 30 / 1e6:.3f} MHz); "
                 f"Kp {t['kp_hz'] / 1e6:.0f} MHz, OriMag {t['orimag_hz'] / 1e6:.0f} MHz (fits: {t['orimag_fits']}); "
                 f"FIFO depths {t['fifo_depths']}, max {t['fifo_max_occupancy']}, dropped {_dropped(t['fifo_dropped'])}; "
                 f">= 30 fps without overflow: {t['fps_ge_30_no_overflow']}; "
                 f">= 30 fps with clocks <= 100 MHz and no overflow: **{t['realtime']}**")
        if "orimag_hz_needed" in t:
            L.append(f"  * OriMag's budget at {t['width']}x{t['height']}, {r['config']['fps']:.0f} fps needs "
                     f"{t['orimag_hz_needed'] / 1e6:.1f} MHz for one CORDIC module on octave 0 "
                     f"({'fits' if t['orimag_fits'] else 'does not fit: OriMag back-pressures the camera stream and sets the frame rate'})")
        for s in t.get("kp_clock_search", []):
            L.append(f"  * Kp at {s['kp_hz'] / 1e6:.0f} MHz, OriMag {s['orimag_hz'] / 1e6:.0f} MHz: {s['fps']:.2f} fps, "
                     f"FIFO max {s['fifo_max_occupancy']}, dropped {_dropped(s['dropped'])}"
                     f"{' (overflow)' if any(s['overflow']) else ' (keeps up)'}")
    verdict = []
    for size, t in r["throughput"].items():
        if " " in size:
            continue
        line = f"{size}: {'yes' if t['realtime'] else 'no'}"
        if not t["realtime"] and "kp_clock_search" in t:
            ks = t["kp_clock_search"]
            ok = [x for x in ks if not any(x["overflow"])]
            line += (f" (at the configured clocks {t['fps']:.1f} fps"
                     + (f", OriMag limits the rate: it needs {t['orimag_hz_needed'] / 1e6:.1f} MHz" if not t["orimag_fits"] else "")
                     + (f"; with OriMag at {ks[0]['orimag_hz'] / 1e6:.0f} MHz the Kp at {ks[0]['kp_hz'] / 1e6:.0f} MHz "
                        f"{'overflows' if any(ks[0]['overflow']) else 'keeps up'}" if ks else "")
                     + (f"; the Kp keeps up from {ok[0]['kp_hz'] / 1e6:.0f} MHz (measured, {ok[0]['fps']:.2f} fps)" if ok
                        else "; no Kp clock tried keeps up") + ")")
        verdict.append(line)
    L += ["", "**30 fps with every clock <= 100 MHz and no FIFO overflow** — " + "; ".join(verdict) + "."]
    if "640x480" not in r["throughput"]:
        L.append("* 640x480: not simulated in a quick run.")
    L += ["", f"Step times (s): {r['timings_s']}", ""]
    return "\n".join(L)


# ---------------------------------------------------------------- sweeps
def _parse_depth_list(text: str, octaves: int = 3) -> list[tuple]:
    pts = []
    for item in (text or "").split(","):
        item = item.strip()
        if not item:
            continue
        try:
            vals = tuple(int(v) for v in item.split(":"))
        except ValueError:
            raise UserError(f"--depths: {item!r} is not an integer or D0:D1:D2") from None
        if len(vals) == 1:
            vals = vals * octaves
        if len(vals) != octaves or min(vals) < 1:
            raise UserError(f"--depths: {item!r} needs one depth or {octaves} colon-separated depths, each >= 1")
        pts.append(vals)
    if not pts:
        raise UserError("--depths: no depth given")
    return pts


def _parse_bits(text: str) -> list[tuple]:
    pts = []
    for item in text.split(","):
        item = item.strip().lower()
        if not item:
            continue
        signed = item.startswith("s")
        try:
            b = int(item[1:] if signed else item)
        except ValueError:
            raise UserError(f"--bits: {item!r} is not N (unsigned) or sN (signed)") from None
        if not (2 <= b <= 9 if signed else 1 <= b <= 8):
            raise UserError(f"--bits: {item!r} out of range (unsigned 1..8, signed 2..9)")
        pts.append((b, signed))
    if not pts:
        raise UserError("--bits: no width given")
    return pts


def cmd_sweep(args):
    workers = _workers(args.workers)
    w, h = _parse_size(args.size)
    _config(width=w, height=h)
    if args.what == "fifo-depth":
        _parse_depth_list(args.depths)
        if args.frames is not None and args.frames < 1:
            raise UserError("--frames must be >= 1")
    else:
        _parse_bits(args.bits)
    out = _out_dir(args.out)
    if args.what == "fifo-depth":
        return _sweep_fifo(args, out, w, h, workers)
    return _sweep_bits(args, out, w, h, workers)


def _sweep_fifo(args, out, w, h, workers):
    from tqdm import tqdm

    depths = _parse_depth_list(args.depths)
    base = _config(width=w, height=h)
    pixel_hz = float(args.pixel_hz) if args.pixel_hz else None
    names = list(PHOTOS) + ["noise", "brick", "checker"]
    imgs = {n: photo(n, w, h) for n in PHOTOS} | worst_case_frames(w, h)
    n = args.frames or len(names)
    if n < 1:
        raise UserError("--frames must be >= 1")
    order = [names[k % len(names)] for k in range(n)]
    frames = [imgs[nm] for nm in order]
    tasks = [(d, (w, h), frames, order, base.kp_hz, pixel_hz) for d in depths]
    pts = []
    for r in tqdm(_pool_map(_fifo_task, tasks, workers), total=len(tasks), desc="fifo-depth", unit="point"):
        pts.append(r)
        print(f"depths {r['depths']}: max occupancy {r['max_occupancy']}, dropped {r['dropped']}")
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
           "pixel_hz": pixel_hz or base.pixel_clock_hz, "kp_hz": base.kp_hz}
    msg = (f"worst-case image {worst}: needs {per_image[worst]} words per octave "
           f"(photographs: {photo_need}; all {len(per_image)} images: {all_need}) at depths {ref['depths']}"
           + (" (that point overflowed too: a lower bound)" if res["reference_overflowed"] else ""))
    res["statement"] = msg
    print(msg)
    write_json(str(out / "sweep_fifo_depth.json"), res)
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.4), dpi=100)
    lab = ["/".join(map(str, p["depths"])) for p in pts]
    x = np.arange(len(pts))
    for o in range(base.octaves):
        a1.plot(x, [p["max_occupancy"][o] for p in pts], "o-", label=f"octave {o} max")
        a1.plot(x, [p["depths"][o] for p in pts], ":", color=f"C{o}", lw=0.8)
        a2.plot(x, [p["dropped"][o] for p in pts], "o-", label=f"octave {o}")
    for ax, t in ((a1, "max occupancy (dotted: depth)"), (a2, "words dropped")):
        ax.set_xticks(x)
        ax.set_xticklabels(lab, fontsize=7, rotation=20)
        ax.set_xlabel("FIFO depths")
        ax.set_title(t, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(f"FIFO depth sweep, {len(order)} frames {w}x{h} (worst: {worst} needs {per_image[worst]})", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "sweep_fifo_depth.png")
    plt.close(fig)
    return 0


def _sweep_bits(args, out, w, h, workers):
    from tqdm import tqdm

    from .evaluate import TRANSFORMS

    bits = _parse_bits(args.bits)
    if args.quick:
        names, trs = list(PHOTOS[:2]), ["rot30", "scale0.8"]
    else:
        names, trs = list(PHOTOS), ["rot30", "scale0.8", "rot30+scale0.8"]
    images = [photo(n, w, h) for n in names]
    tasks = []
    for b, s in bits:
        cfg = _config(width=w, height=h, dog_bits=b, dog_signed=s)
        tasks.append((f"{'s' if s else ''}{b}", cfg, images, trs, args.ratio))
    pts = []
    for name, res, secs in tqdm(_pool_map(_eval_task, tasks, workers), total=len(tasks), desc="dog-bits",
                                unit="point"):
        g, o = res["average"]["golden"], res["average"]["opencv"]
        pts.append({"dog": name, "bits": int(name.lstrip("s")), "signed": name.startswith("s"),
                    "features_per_frame": g["features_per_frame"], "matches": g["matches"],
                    "correct": g["correct"], "false": g["matches"] - g["correct"],
                    "correct_rate": g["correct_rate"], "opencv_correct_rate": o["correct_rate"], "seconds": secs})
        print(f"DoG {name}: {g['features_per_frame']:.0f} features/frame, {g['matches']} matches, "
              f"{_pct(g['correct_rate'])} correct")
    res = {"size": f"{w}x{h}", "images": names, "transforms": trs, "ratio": args.ratio, "points": pts,
           "transforms_def": {t: TRANSFORMS[t] for t in trs}}
    write_json(str(out / "sweep_dog_bits.json"), res)
    plt = _plt()
    fig, a1 = plt.subplots(figsize=(6, 3.4), dpi=100)
    x = np.arange(len(pts))
    a1.bar(x, [p["features_per_frame"] for p in pts], color="#9ecae1", label="features/frame")
    a1.set_ylabel("features per frame")
    a2 = a1.twinx()
    a2.plot(x, [p["correct_rate"] for p in pts], "o-", color="#d62728", label="correct-match rate")
    a2.set_ylim(0, 1)
    a2.set_ylabel("correct-match rate")
    a1.set_xticks(x)
    a1.set_xticklabels([("signed " if p["signed"] else "") + f"{p['bits']} bit" for p in pts], fontsize=7)
    a1.set_title(f"DoG width vs features and correct matches ({len(names)} images x {len(trs)} transforms)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "sweep_dog_bits.png")
    plt.close(fig)
    return 0


# ---------------------------------------------------------------- command line
def add_parsers(sub) -> None:
    """Register ``reproduce`` and ``sweep`` on the ``siftrtl`` subparsers."""
    r = sub.add_parser("reproduce", help="the paper's tables and figures (Table I, FIFOs, Kp, accuracy, fps)")
    r.add_argument("--out", default="reproduce", metavar="DIR", help="output directory (default ./reproduce)")
    r.add_argument("--quick", action="store_true",
                   help="small inputs (64x48 FIFO frames, 2 images x 2 transforms, no 640x480): a few minutes")
    r.add_argument("--workers", type=int, default=1, help="processes for the accuracy runs (default 1)")
    r.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("sweep", help="parameter sweeps: fifo-depth (Verilator) or dog-bits (golden + OpenCV)")
    s.add_argument("what", choices=["fifo-depth", "dog-bits"])
    s.add_argument("--depths", default="16,32,64,127:256:512",
                   help="fifo-depth points, comma-separated; each D (all octaves) or D0:D1:D2 "
                        "(default 16,32,64,127:256:512)")
    s.add_argument("--frames", type=int, help="fifo-depth: frames (photographs, noise, brick, checkerboard, cycled)")
    s.add_argument("--bits", default="3,4,5,6,7,8,s9", help="dog-bits points: N unsigned, sN signed (default 3..8,s9)")
    s.add_argument("--quick", action="store_true", help="dog-bits: 2 images x 2 transforms")
    s.add_argument("--ratio", type=float, default=MATCH_RATIO, help=f"dog-bits ratio test (default {MATCH_RATIO})")
    s.add_argument("--size", default="320x240", metavar="WxH", help="frame size (default 320x240)")
    s.add_argument("--pixel-hz", type=float, help="fifo-depth: pixel clock (default width*height*30)")
    s.add_argument("--workers", type=int, default=1, help="parallel processes, one point each (default 1)")
    s.add_argument("--out", default="sweep", metavar="DIR", help="output directory (default ./sweep)")
    s.set_defaults(func=cmd_sweep)
