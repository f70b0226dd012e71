"""The paper's figures and the tables that put this design beside them (Table I, report.md).

``PAPER`` holds what Bonato et al. 2008 report (IV-B1 Table I, IV-C3 FIFO occupancy and Kp cycles,
IV-C2 CORDIC cycles, V-A accuracy); :func:`table1` computes Table I's required and achieved gains from a
configuration and measured Kp / DoG figures; :func:`kp_measured` turns Kp's cycle counters into the
paper's per-word classes; :func:`markdown` writes ``report.md`` from the report dictionary that
:mod:`sim.experiments.reproduce` measures.
"""

from __future__ import annotations

from golden.config import SiftConfig
from hdl.kp import kp_cycles
from hdl.orimag import orimag_budget

__all__ = ["PAPER", "kp_measured", "table1", "markdown", "pct", "fmt_dropped"]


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



# ---------------------------------------------------------------- Table I
def kp_measured(status: dict, cfg) -> dict:
    """Kp cycles per DoG word class from the simulated counters (``hdl.top.KP_STATUS``)."""
    KP_CYCLES = kp_cycles(cfg)
    def div(a, b):
        return a / b if b else None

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
    bud = orimag_budget(cfg)
    row("OriMag", P * fps, 6 * cfg.cordic_iterations, cfg.orimag_hz, "orimag",
        sum(b["achieved_gain"] for b in bud),
        "; ".join(f"{b['module']} (octaves {','.join(map(str, b['octaves']))}): {b['cycles_per_pixel']} cycles/pixel, "
                  f"{b['cycles_needed']:,} of {b['cycles_available']:,.0f} cycles/frame "
                  f"({100 * b['utilisation']:.0f} %)"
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



def fmt_dropped(v) -> str:
    """Dropped-word counters saturate at 16 bits."""
    return "[" + ", ".join(f">={x}" if x >= 0xFFFF else str(x) for x in v) + "]"


def markdown(r: dict) -> str:
    """report.md from the report dict (also from a report.json read back)."""
    P = r["paper_published"]
    pp = r["paper"]
    L = ["# siftrtl reproduction of Bonato et al. 2008"
         + (" (QUICK RUN: small inputs, not the paper numbers)" if r["quick"] else ""),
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
          "(`hdl.orimag.cordic.cordic_cycles_per_pixel`, as `Cordic.cycles_per_pixel`; "
          "cycle-measured by tests/test_hdl_cordic.py) |",
          f"| FIFO max occupancy with the paper's arithmetic (`--preset paper`) | "
          f"{' / '.join(map(str, P['fifo_max_occupancy']))} | {' / '.join(map(str, pp['fifo_max_occupancy']))} |",
          f"| Kp cycles, stability check, `--preset paper` | {pk['stability_min']}-{pk['stability_max']} | "
          f"{pp['kp_cycles']['stability_min']}-{pp['kp_cycles']['stability_max']} "
          f"(design max {pp['kp_cycles']['stability_max_design']}) |"]
    for ratio in r["correct_match_rate"]:
        paper_rate = f"{100 * P['correct_match_rate']:.2f} % (BBF)" if ratio == "0.6" else "-"
        L.append(f"| correct-match rate, ratio {ratio} (golden = RTL; {r['accuracy_set']}) | {paper_rate} | "
                 f"{pct(r['correct_match_rate'][ratio])}, {r['correct_matches'][ratio]} correct (OpenCV "
                 f"{pct(r['opencv_correct_match_rate'][ratio])}, {r['opencv_correct_matches'][ratio]}); "
                 f"`--preset paper` {pct(pp['correct_match_rate'][ratio])}, {pp['correct_matches'][ratio]} |")
    for size, t in r["throughput"].items():
        pf = P["fps"].get(size)
        rate = f"{t['frame_ms']:.2f} ms / {t['fps']:.2f} fps" if t["fps"] else "rate not measured (one frame)"
        L.append(f"| frame time / rate {size} | {'33 ms / 30 fps' if pf else '-'} | {rate}"
                 f", {t['camera_overruns']} camera pixels lost (pixel {t['pixel_hz'] / 1e6:.3f} MHz, "
                 f"Kp {t['kp_hz'] / 1e6:g} MHz, OriMag {t['orimag_hz'] / 1e6:g} MHz) |")
    L = [x for x in L if x is not None] + [""]
    L += ["## Table I: required vs achieved parallelism", "",
          "Required gain = real-time throughput x operations per result / clock (IV-B1). The DoG block of this "
          "design runs at the pixel clock (one pixel per clock per filter, all filters at once) where the paper "
          "assumed 50 MHz; the paper's figure at 50 MHz is given beside it.", "",
          "| block | throughput (/s) | ops/result | clock | required gain | paper required | achieved gain "
          "| measured |",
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
    if r.get("descriptors_hw"):
        L += ["", "## Descriptors in hardware (the feature camera)", "",
              "The descriptor engine (hdl/descriptor) on the camera's frames in Verilator at the configured clocks; "
              "the paper's NIOS II takes 11.7 ms per descriptor.", "",
              "| frames | size | features/frame | descriptors/frame | fps | descriptors/s | NIOS II /s | engine cycles "
              "per descriptor (mean) | one descriptor pass (min-max) | cycles/feature (min-max) | features dropped "
              "(queue / late) | RTL == golden (what came out) |",
              "|---|---|---|---|---:|---:|---:|---:|---|---|---|---|"]
        for d in r["descriptors_hw"].values():
            L.append(f"| {d['frames']} | {d['width']}x{d['height']} | {', '.join(map(str, d['features_per_frame']))} | "
                     f"{', '.join(map(str, d['descriptors_per_frame']))} | {d['fps']:.2f} | "
                     f"{d['descriptors_per_s']:,.0f} | "
                     f"{d['nios_ii_descriptors_per_s']:.0f} | {d['cycles_per_descriptor_mean']:.0f} "
                     f"({d['us_per_descriptor']:.2f} us at {d['orimag_hz'] / 1e6:g} MHz) | "
                     f"{d['cycles_per_descriptor_min']}-{d['cycles_per_descriptor_max']} | "
                     f"{d['cycles_per_feature_min']}-{d['cycles_per_feature_max']} | {d['dropped_full']} / "
                     f"{d['dropped_late']} | {d['rtl_equals_golden']} ({d['emitted_equal_golden']}) |")
    L += ["", "## DoG->Kp FIFOs (five photographs)", "", "![FIFO occupancy](fifo.png)", "",
          "| frame | octave 0 | octave 1 | octave 2 |", "|---|---:|---:|---:|"]
    for name, m in r["fifo_max_per_frame"].items():
        L.append(f"| {name} | " + " | ".join(map(str, m)) + " |")
    L.append("| **max** (paper 11 / 28 / 50) | " + " | ".join(f"**{v}**" for v in r["fifo_max_occupancy"]) + " |")
    L += ["", f"Words dropped: {r['fifo_dropped']}.", "",
          "## Accuracy (golden model, equal to the RTL bit for bit)", "",
          f"Set: {r['accuracy_set']}. Golden and OpenCV SIFT matched by the same FLANN search and ratio test at "
          f"the same ratio; recall = correct matches / repeated features.", "",
          "| configuration | method | ratio | feat/frame | repeat. | matches | correct | rate | recall |",
          "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n in ("default", "paper preset"):
        a = r["accuracy"][n]
        for ratio in a["golden"]["by_ratio"]:
            for m, label in (("golden", "golden"), ("opencv", "OpenCV")):
                g = a[m]
                b = g["by_ratio"][ratio]
                L.append(f"| {n} | {label} | {ratio} | {g['features_per_frame']:.0f} | {pct(g['repeatability'])} | "
                         f"{b['matches']} | {b['correct']} | {pct(b['rate'])} | {pct(b['recall'])} |")
    abl = [n for n in r["accuracy"] if n.startswith("fig")]
    L += ["", "Fig. 5 / Fig. 2 variants of the default (dev set subset, ratio 0.6):", "",
          "| variant | pairs | golden feat/frame | matches | correct | rate |", "|---|---:|---:|---:|---:|---:|"]
    for n in abl:
        g = r["accuracy"][n]["golden"]
        b = g["by_ratio"]["0.6"]
        L.append(f"| {n} | {g['pairs']} | {g['features_per_frame']:.0f} | {b['matches']} | {b['correct']} | "
                 f"{pct(b['rate'])} |")
    if abl:
        a1 = r["accuracy"][abl[0]]
        L += ["", f"Variant pairs: images {', '.join(a1['images'])} x transforms {', '.join(a1['transforms'])}. "
              f"Paper: 630 features, 135 matches, 95.74 % correct over 30 camera pairs. Fig. 5 in the paper: signed "
              f"9-bit DoG roughly doubles the features, with similar correct/false proportions.", ""]
    L += [
          "![matches](matches.png) ![DoG octave 0](dog_octave0.png) ![ablations](ablations.png)", "",
          f"Fig. 11 pair (coffee, rot30+scale0.8): {r['fig11_pair']['matches']} matches, "
          f"{r['fig11_pair']['correct']} correct.", "", "## Throughput", ""]
    L += ["Each row streams bundled photographs from a camera with the sensor's timing (one pixel per pixel "
          "clock during active video, nothing in the blanking, never waiting) through the whole design in "
          "Verilator; fps is measured between frames; overruns are camera pixels the design could not take.", "",
          "| resolution | sensor (line x frame clocks) | pixel / Kp / OriMag MHz | CORDIC units, Kp cores | fps | "
          "camera overruns | FIFO max (depths) | dropped | Kp busy | RTL == golden | area (ALUTs / RAM bits / mult) | "
          "real time, clocks <= 100 MHz |",
          "|---|---|---|---|---:|---:|---|---|---:|---|---|---|"]
    for size, t in r["throughput"].items():
        s = t["sensor"]
        area = t.get("area")
        a_txt = (f"{area['aluts']:,} / {area['ram_bits']:,} / {area['mult18']:g}" if area else "not run (`--area`)")
        kp = "-" if t.get("kp_utilisation") is None else f"{100 * t['kp_utilisation']:.0f} %"
        L.append(f"| {size} | {s['line_clocks']} x {s['frame_clocks'] // s['line_clocks']} | "
                 f"{t['pixel_hz'] / 1e6:.3f} / {t['kp_hz'] / 1e6:g} / {t['orimag_hz'] / 1e6:g} | "
                 f"{'+'.join(map(str, t['cordic_units']))}, {t['kp_cores']} | {t['fps']:.2f} | "
                 f"{t['camera_overruns']} | "
                 f"{t['fifo_max_occupancy']} ({t['fifo_depths']}) | {fmt_dropped(t['fifo_dropped'])} | {kp} | "
                 f"{t['rtl_equals_golden']} | {a_txt} | **{'yes' if t['realtime'] else 'no'}** |")
    L += [""] + [f"* {size}: sensor timing from {t['sensor']['source']}"
                 + (f"; OriMag too slow: {'; '.join(t['orimag_shortfall'])}" if t["orimag_shortfall"] else "")
                 for size, t in r["throughput"].items()]
    if "640x480" not in r["throughput"]:
        L.append("* 640x480: not simulated in a quick run.")
    L += ["", f"Step times (s): {r['timings_s']}", ""]
    return "\n".join(L)




def pct(v):
    return "n/a" if v is None else f"{100 * v:.1f} %"
