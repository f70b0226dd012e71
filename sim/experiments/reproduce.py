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
  (:func:`sim.experiments.evaluate.evaluate`), a match plot (Fig. 11), octave 0's DoG images (Fig. 10), and a
  Verilator run of the A images checked bit for bit against the golden model used for accuracy;
* Fig. 5 (unsigned 5-bit vs signed 9-bit DoG) and a subset of Fig. 2 (refinement, stability checks,
  orientation scale);
* throughput at 320x240 and 640x480 from cycle simulation, and the FIFOs' behaviour at 640x480.

The tables beside the paper are :mod:`sim.experiments.tables`, the plots :mod:`sim.plots`; the
command line is :mod:`sim.cli.experiments`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from golden.config import SiftConfig, orimag_shortfall, preset, sensor_timing
from golden.descriptor import DESCRIPTOR_PRESETS, DescriptorParams, descriptors
from golden.descriptor_int import descriptor_records
from golden.match import MATCH_RATIO, correct_matches, match
from golden.pipeline import run as golden_run
from hdl.orimag import cordic_cycles_per_pixel, orimag_budget
from synth.estimate import estimate

from ..io import PHOTOS, UserError, atomic_output, dense_texture, write_json
from ..plots import plot_bars, plot_dogs, plot_fifo, plot_matches
from ..system import compare, golden_frames, run_frames
from .common import eval_task, out_dir, photo, pool_map, run_verilator
from .datasets import warp
from .evaluate import TRANSFORMS, golden_features
from .tables import PAPER, kp_measured, markdown, table1

__all__ = ["reproduce"]

#: The Kp cycle figures report.json keeps (``tables.kp_measured``).
KP_REPORT = ("border", "noncandidate", "noncandidate_quick", "noncandidate_tested", "candidate_word",
             "candidate_word_min", "candidate_word_max", "stability_min", "stability_max", "stability_max_design",
             "cycles_per_word")


def measure_throughput(cfg: SiftConfig, names, area: bool = False) -> dict:
    """One resolution's real-time figures: the camera (sensor timing) streams the bundled photographs
    ``names`` at ``cfg``'s clocks through the whole design in Verilator; what it measured beside the
    configuration (sensor timing, clocks, units), and with ``area`` the Yosys estimate of the design."""
    frames = [photo(n, cfg.width, cfg.height) for n in names]
    r = run_verilator(frames, cfg)
    ok = all(c["matches_golden"] for c in compare(r, golden_frames(frames, cfg, r)))
    hb, vb = cfg.blanking
    st = r.kp_status
    kp_used = st["cycles_border"] + st["cycles_noncand"] + st["cycles_cand"]
    lost = int(sum(r.camera_lost))
    t = {
        "width": cfg.width, "height": cfg.height, "frames": len(frames), "images": list(names),
        "sensor": {"h_blank": hb, "v_blank": vb, "line_clocks": cfg.line_clocks, "frame_clocks": cfg.frame_clocks,
                   "source": sensor_timing(cfg.width, cfg.height)[2]},
        "pixel_hz": cfg.pixel_clock_hz, "kp_hz": cfg.kp_hz, "orimag_hz": cfg.orimag_hz,
        "clocks_le_100mhz": max(cfg.clocks.values()) <= 100e6,
        "cordic_units": list(cfg.cordic_units[:len(cfg.cordic_groups)]), "kp_cores": cfg.kp_cores,
        "fifo_depths": list(cfg.fifo_depths), "orimag_fifo_depths": list(cfg.orimag_fifo_depths),
        "fps": r.fps, "frame_ms": 1e3 / r.fps if r.fps else None, "camera_overruns": lost,
        "camera_overruns_per_frame": r.camera_lost,
        "fifo_max_occupancy": r.fifo_max_total, "fifo_overflow": r.fifo_overflow, "fifo_dropped": r.fifo_dropped,
        "kp_utilisation": kp_used / (r.cycles["kp"] * cfg.kp_cores) if r.cycles.get("kp") else None,
        "orimag_shortfall": [s for g in range(len(cfg.cordic_groups)) if (s := orimag_shortfall(cfg, g))],
        "rtl_equals_golden": ok, "sim_s_per_frame": r.sim_s / len(frames), "area": None,
    }
    t["realtime"] = bool(t["fps"] is not None and t["fps"] >= 30.0 - 1e-6 and t["clocks_le_100mhz"] and lost == 0
                         and not any(t["fifo_overflow"]) and ok)
    if area:
        est = estimate(cfg, ["top"])["total"]
        t["area"] = {k: est[k] for k in ("aluts", "registers", "ram_bits", "mult18")} | {"pct": est["pct"]}
    return t


#: The paper's software descriptor: 11.7 ms per descriptor on the NIOS II (V, Table III).
NIOS_II_S_PER_DESCRIPTOR = 11.7e-3


def measure_descriptors(cfg: SiftConfig, frames, label: str) -> dict:
    """The feature camera (SiftTop with the descriptor engine) on ``frames`` in Verilator at ``cfg``'s
    clocks: descriptors per frame and per second at the frame rate the camera ran, the engine's cycles,
    what it dropped, and whether every descriptor equals golden.descriptor_int's."""
    r = run_frames(frames, cfg, backend="verilator", descriptors=True)
    if r.stop_reason != "done":
        raise UserError(f"simulation stopped early ({r.stop_reason})")
    gold = golden_frames(frames, cfg, r)
    checks = compare(r, gold)
    n = [len(d) for d in r.descriptors]
    # with drops the frame differs from golden's; what did come out must still be golden's, byte for byte
    emitted_ok = True
    for k, g in enumerate(gold):
        want = {d.tobytes() for d in descriptor_records(g.orimag, g.features, cfg)}
        emitted_ok &= all(d.tobytes() in want for d in r.descriptors[k])
    st = r.desc_status
    return {"frames": label, "width": cfg.width, "height": cfg.height,
            "features_per_frame": [len(f) for f in r.features], "descriptors_per_frame": n, "fps": r.fps,
            "descriptors_per_s": float(np.mean(n) * r.fps) if r.fps else None,
            "nios_ii_descriptors_per_s": 1.0 / NIOS_II_S_PER_DESCRIPTOR,
            "orimag_hz": cfg.orimag_hz, "cycles_per_descriptor_mean": r.desc_cycles["work_per_descriptor"],
            "cycles_per_feature_min": r.desc_cycles["feature_min"],
            "cycles_per_feature_max": r.desc_cycles["feature_max"],
            "cycles_per_descriptor_min": r.desc_cycles["descriptor_min"],
            "cycles_per_descriptor_max": r.desc_cycles["descriptor_max"],
            "us_per_descriptor": r.desc_cycles["work_per_descriptor"] / cfg.orimag_hz * 1e6,
            "dropped_full": st["dropped_full"], "dropped_late": st["dropped_late"], "queue_max": st["queue_max"],
            "camera_overruns": int(sum(r.camera_lost)), "fifo_dropped": r.fifo_dropped,
            "rtl_equals_golden": all(c["matches_golden"] for c in checks), "emitted_equal_golden": bool(emitted_ok)}


def reproduce(out, quick: bool = False, workers: int = 1, quiet: bool = False, hd: bool = False,
              area: bool = False) -> dict:
    """Measure everything (see the module docstring) into ``out`` (a directory: report.json, report.md,
    PNG plots); returns the report dictionary. ``workers`` processes run the accuracy experiments;
    ``hd`` adds 1280x720, ``area`` the Yosys estimate of the whole design at each resolution (slow)."""
    out = out_dir(out)
    quick = bool(quick)
    t_start = time.perf_counter()
    full = SiftConfig()
    paper_cfg = full.replace(**preset("paper"))
    paper_params = DescriptorParams(**DESCRIPTOR_PRESETS["paper"])
    if quick:
        # 64x48 frames at the 320x240 pixel clock: the Kp has as many cycles per pixel as at full size.
        fcfg = SiftConfig(width=64, height=48).replace(pixel_hz=full.pixel_clock_hz)
        acc_set, acc_images, acc_transforms = "dev", PHOTOS[:2], ["rot30", "scale0.8"]
        abl_images, abl_transforms = acc_images, acc_transforms
    else:
        fcfg = full
        acc_set, acc_images, acc_transforms = "test", None, None
        abl_images, abl_transforms = PHOTOS, ["rot30", "scale0.8", "rot30+scale0.8"]
    fcfg_paper = fcfg.replace(**preset("paper"))
    steps = ["FIFO / Kp / golden check (Verilator, 5 photographs; default and paper preset)", "throughput 320x240",
             "throughput 640x480", "descriptors in hardware (320x240 photographs and dense frames, 640x480)",
             "accuracy and Fig. 5 / Fig. 2 (golden vs OpenCV)", "figures", "report"]
    bar = tqdm(total=len(steps), desc="reproduce", unit="step", disable=quiet)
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
    run5 = run_verilator(frames, fcfg)
    gold5 = [golden_run(f, fcfg) for f in frames]
    checks = compare(run5, gold5)
    fifo_max = [max(fr[o] for fr in run5.fifo_max) for o in range(fcfg.octaves)]
    plot_fifo(out / "fifo.png", run5, fcfg.fifo_depths)
    kp = kp_measured(run5.kp_status, fcfg)
    # the paper's arithmetic (--preset paper), the same frames
    run5p = run_verilator(frames, fcfg_paper)
    checks_p = compare(run5p, [golden_run(f, fcfg_paper) for f in frames])
    kp_p = kp_measured(run5p.kp_status, fcfg_paper)
    done(0, t0)

    # 2. throughput at 320x240: frame period measured over back-to-back frames at the needed pixel clock
    step(1)
    t0 = time.perf_counter()
    # at least two frames each: a frame rate is measured between frames
    throughput = {"320x240": measure_throughput(full, PHOTOS if not quick else PHOTOS[:2], area=area)}
    done(1, t0)

    # 3. 640x480 with the paper's units (it cannot keep up) and with the parallelism the vga preset adds;
    # 1280x720 (hd720 preset) only when asked.
    step(2)
    t0 = time.perf_counter()
    if not quick:
        throughput["640x480 paper units"] = measure_throughput(SiftConfig(width=640, height=480), PHOTOS[:2])
        throughput["640x480"] = measure_throughput(SiftConfig(**preset("vga")), PHOTOS, area=area)
        if hd:
            throughput["1280x720"] = measure_throughput(SiftConfig(**preset("hd720")), PHOTOS[:2], area=area)
    done(2, t0)

    # 3b. the feature camera: descriptors on chip, the photographs and two dense frames at 320x240
    step(3)
    t0 = time.perf_counter()
    dcfg = fcfg if quick else full
    desc_hw = {"photographs": measure_descriptors(dcfg, [photo(n, dcfg.width, dcfg.height) for n in
                                                          (PHOTOS[:2] if quick else PHOTOS)], "photographs")}
    if not quick:
        desc_hw["dense"] = measure_descriptors(full, [dense_texture(full.width, full.height, seed=s) for s in (1, 2)],
                                               "dense texture (sim.io.dense_texture, seeds 1, 2)")
        vga = SiftConfig(**preset("vga"))
        desc_hw["640x480"] = measure_descriptors(vga, [photo(n, vga.width, vga.height) for n in PHOTOS[:2]],
                                                 "photographs, --preset vga")

    done(3, t0)

    # 4. accuracy (golden model; RTL == golden checked in step 1): the default and the paper preset on the
    # test set (quick: a dev subset), golden and OpenCV at the same ratios; Fig. 5 / Fig. 2 on the dev set
    step(4)
    t0 = time.perf_counter()
    variants = [("default", full, None, acc_set, acc_images, acc_transforms),
                ("paper preset", paper_cfg, paper_params, acc_set, acc_images, acc_transforms)]
    abl = [("fig5: 5-bit unsigned", full.replace(dog_signed=False, dog_bits=5)),
           ("fig5: 9-bit signed", full),
           ("fig2: refinement off", full.replace(refine=False)),
           ("fig2: contrast+edge off", full.replace(stability=False))]
    abl += [(f"fig2: orientation from G{s}", full.replace(orimag_scale=s)) for s in (0, 1, 3, 4)
            if s != full.orimag_scale]
    variants += [(n, c, None, "dev", abl_images, abl_transforms) for n, c in abl]
    acc = {}
    for name, res, secs in pool_map(eval_task, variants, workers):
        acc[name] = res
    done(4, t0)

    # 5. figures: Fig. 11 (matches of one pair), Fig. 10 (DoG images)
    step(5)
    t0 = time.perf_counter()
    a = photo("coffee", full.width, full.height)
    B, H = warp(a, *TRANSFORMS["rot30+scale0.8"])
    pa, da, _, _ = golden_features(a, full)
    pb, db, _, _ = golden_features(B, full)
    idx = match(da, db, MATCH_RATIO)
    ok = correct_matches(pa[idx[:, 0]], pb[idx[:, 1]], H, 3.0) if len(idx) else np.zeros(0, bool)
    pairs = [[float(pa[i][0]), float(pa[i][1]), float(pb[j][0]), float(pb[j][1])] for i, j in idx]
    plot_matches(out / "matches.png", a, B, pairs, ok,
                 title=f"coffee, rot30+scale0.8: {len(pairs)} matches, {int(ok.sum())} correct (ratio {MATCH_RATIO})")
    ga = golden_run(a, full)
    plot_dogs(out / "dog_octave0.png", ga.dogs[0], full)
    gp = golden_run(a, paper_cfg)
    plot_dogs(out / "dog_octave0_paper.png", gp.dogs[0], paper_cfg)
    t_sw = time.perf_counter()
    sw_idx, _, _ = descriptors(ga.orimag, ga.features, full)
    sw_per_feature = (time.perf_counter() - t_sw) / max(1, len(sw_idx))
    labels = [n for n, *_ in variants[2:]]
    plot_bars(out / "ablations.png", [n.replace("fig5: ", "").replace("fig2: ", "") for n in labels],
              {"golden correct-match rate": [acc[n]["average"]["golden"]["by_ratio"]["0.6"]["rate"] for n in labels]},
              "Fig. 5 / Fig. 2 subset: correct-match rate at ratio 0.6 (golden model)", "rate", rate=True)
    done(5, t0)

    # 6. report
    step(6)
    rows = table1(full, kp, float(full.frame_clocks), sw_per_feature)
    def by_ratio(n, m, key):
        return {r: v[key] for r, v in acc[n]["average"][m]["by_ratio"].items()}

    def accuracy_keys(n):
        return {"correct_match_rate": by_ratio(n, "golden", "rate"),
                "opencv_correct_match_rate": by_ratio(n, "opencv", "rate"),
                "correct_matches": by_ratio(n, "golden", "correct"),
                "opencv_correct_matches": by_ratio(n, "opencv", "correct"),
                "features_per_frame": acc[n]["average"]["golden"]["features_per_frame"],
                "opencv_features_per_frame": acc[n]["average"]["opencv"]["features_per_frame"],
                "repeatability": acc[n]["average"]["golden"]["repeatability"],
                "opencv_repeatability": acc[n]["average"]["opencv"]["repeatability"]}

    report = {
        "quick": quick,
        "frame_size_fifo": f"{fcfg.width}x{fcfg.height}",
        "fifo_depths": list(fcfg.fifo_depths),
        "fifo_max_occupancy": fifo_max,
        "fifo_max_per_frame": {PHOTOS[k]: run5.fifo_max[k] for k in range(len(PHOTOS))},
        "fifo_dropped": run5.fifo_dropped,
        "kp_cycles": {k: kp[k] for k in KP_REPORT},
        "kp_counters": kp["counters"],
        "cordic_cycles_per_pixel": cordic_cycles_per_pixel(full),
        "orimag_budget": orimag_budget(full),
        "rtl_equals_golden": {PHOTOS[k]: checks[k]["matches_golden"] for k in range(len(PHOTOS))},
        "rtl_equals_golden_all": all(c["matches_golden"] for c in checks),
        **accuracy_keys("default"),
        "accuracy_set": acc_set if not quick else f"dev subset: {', '.join(acc_images)} x {', '.join(acc_transforms)}",
        "accuracy": {n: {"set": st, "images": sorted({p["image"] for p in acc[n]["pairs"]}),
                         "transforms": list(acc[n]["per_transform"]),
                         "golden": acc[n]["average"]["golden"], "opencv": acc[n]["average"]["opencv"],
                         "per_transform": acc[n]["per_transform"]}
                     for n, _, _, st, _, _ in variants},
        # the paper's arithmetic (--preset paper): the same accuracy, FIFO and Kp figures
        "paper": {**accuracy_keys("paper preset"),
                  "preset": {**preset("paper"), "descriptor": DESCRIPTOR_PRESETS["paper"]},
                  "fifo_max_occupancy": [max(fr[o] for fr in run5p.fifo_max) for o in range(fcfg.octaves)],
                  "fifo_dropped": run5p.fifo_dropped,
                  "kp_cycles": {k: kp_p[k] for k in KP_REPORT},
                  "rtl_equals_golden_all": all(c["matches_golden"] for c in checks_p)},
        "fig11_pair": {"image": "coffee", "transform": "rot30+scale0.8", "matches": len(pairs),
                       "correct": int(ok.sum())},
        "fps": {k: (throughput[k]["fps"] if k in throughput else None) for k in ("320x240", "640x480")}
               | ({"1280x720": throughput["1280x720"]["fps"]} if "1280x720" in throughput else {}),
        "camera_overruns": {k: (throughput[k]["camera_overruns"] if k in throughput else None)
                            for k in ("320x240", "640x480")}
                           | ({"1280x720": throughput["1280x720"]["camera_overruns"]}
                              if "1280x720" in throughput else {}),
        "throughput": throughput,
        "descriptors_hw": desc_hw,
        "table1": rows,
        "paper_published": PAPER,
        "timings_s": timings,
        "config": full.summary(),
    }
    report["wall_s"] = round(time.perf_counter() - t_start, 1)
    write_json(str(out / "report.json"), report)
    with atomic_output(out / "report.md") as tmp:
        Path(tmp).write_text(markdown(report))
    bar.update(1)
    bar.close()
    return report


