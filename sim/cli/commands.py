# amaranth: UnusedElaboratable=no
"""The subcommands that run the golden model or the RTL on the user's images: ``golden``, ``match``,
``simulate``, ``fifo``, ``bench``, ``evaluate`` (parsers and dispatch; the work is done in
:mod:`golden`, :mod:`sim.system` and :mod:`sim.experiments`)."""

from __future__ import annotations

import sys
import time

from golden.match import MATCH_RATIO

from ..io import SAMPLE, UserError, check_writable, load_frames, load_image, write_json
from .options import add_config, config_from_args, descriptor_params_from_args, parse_depths

__all__ = ["add_parsers"]


# ---------------------------------------------------------------- golden
def _golden_frame(frame, cfg, params):
    """``(frame, index, angles, desc)``: the golden model's features and every descriptor of them
    (:func:`golden.descriptor.descriptors`; descriptor ``j`` belongs to feature ``index[j]``)."""
    from golden.descriptor import descriptors
    from golden.pipeline import run

    fr = run(frame, cfg)
    idx, angles, desc = descriptors(fr.orimag, fr.features, cfg, params)
    return fr, idx, angles, desc


def cmd_golden(args):
    from ..plots import plot_features
    from ..records import feature_records

    cfg = config_from_args(args)
    path = args.image or str(SAMPLE)
    for out in (args.json, args.plot):
        if out:
            check_writable(out)
    frame, resized = load_image(path, cfg.width, cfg.height)
    t0 = time.perf_counter()
    fr, idx, angles, desc = _golden_frame(frame, cfg, descriptor_params_from_args(args))
    wall = time.perf_counter() - t0
    recs = feature_records(fr.features, cfg, angles, idx)
    if args.descriptors:
        for k, d in zip(idx, desc):         # the dominant orientation's descriptor comes first
            r = recs[int(k)]
            if "descriptor" not in r:
                r["descriptor"] = d.tolist()
            else:
                r.setdefault("extra_descriptors", []).append(d.tolist())
    per_oct = [sum(r["octave"] == o for r in recs) for o in range(cfg.octaves)]
    print(f"{path}: {len(recs)} features (per octave {per_oct}) in {wall * 1000:.1f} ms"
          + (f" [resized to {cfg.width}x{cfg.height}]" if resized else ""))
    from golden.dog import dog_stats
    dstats = dog_stats(fr.dogs, cfg)
    p99 = ", ".join(f"{d['p99']:.0f}" for d in dstats)
    sat = ", ".join(f"{100 * d['saturated']:.2f}" for d in dstats)
    print(f"DoG (LSB {2.0 ** -cfg.dog_frac_bits:g} grey level, max {cfg.dog_max}) per octave: 99th percentile of "
          f"positive values {p99}; saturated {sat} %")
    report = {
        "input": path, "width": cfg.width, "height": cfg.height, "resized": resized, "backend": "golden",
        "frames": [{"features": recs, "fifo_max_occupancy": None, "fifo_overflows": None, "cycles": None,
                    "matches_golden": None,
                    "kp_stats": [{"words": s.words, "border": s.border, "noncandidate": s.noncandidate,
                                  "candidate_words": s.candidate_words, "outcomes": s.outcomes}
                                 for s in fr.kp_stats],
                    "dog_stats": dstats}],
        "wall_s": wall, "sim_cycles_per_s": None, "config": cfg.summary(),
    }
    if args.json:
        write_json(args.json, report)
    if args.plot:
        plot_features(args.plot, frame, recs)
    return 0


# ---------------------------------------------------------------- match
def cmd_match(args):
    import numpy as np

    from golden.features import feature_positions
    from golden.match import correct_matches, match, read_homography

    from ..plots import plot_matches

    cfg = config_from_args(args)
    for out in (args.json, args.plot):
        if out:
            check_writable(out)
    H = None
    if args.homography:
        try:
            H = read_homography(args.homography)
        except (OSError, ValueError) as e:
            raise UserError(f"{args.homography}: {e}") from None
    a, _ = load_image(args.image_a, cfg.width, cfg.height)
    b, _ = load_image(args.image_b, cfg.width, cfg.height)
    params = descriptor_params_from_args(args)
    if args.rtl:
        # the simulated hardware: both images through SiftTop with the descriptor engine, in one run
        if args.backend not in BACKEND_NAMES:
            raise UserError(f"unknown backend {args.backend!r} (choose from {', '.join(BACKEND_NAMES)})")
        _check_engine(cfg, params)
        run = _run_system(args, cfg, [a, b], descriptors=True, params=params)
        n_feats = [len(run.features[0]), len(run.features[1])]
        (ra, rb) = run.descriptors[:2]
        da, db = ra["desc"], rb["desc"]
        pa_all, pb_all = (feature_positions(r, cfg.kp_frac_bits)[:2] for r in (ra, rb))
        ia, ib = np.arange(len(ra)), np.arange(len(rb))
    else:
        fa, ia, _, da = _golden_frame(a, cfg, params)
        fb, ib, _, db = _golden_frame(b, cfg, params)
        n_feats = [len(fa.features), len(fb.features)]
        pa_all = feature_positions(fa.features, cfg.kp_frac_bits)[:2]
        pb_all = feature_positions(fb.features, cfg.kp_frac_bits)[:2]
    idx = match(da, db, ratio=args.ratio)
    xa, ya = pa_all
    xb, yb = pb_all
    pairs = [[float(xa[ia[i]]), float(ya[ia[i]]), float(xb[ib[j]]), float(yb[ib[j]])] for i, j in idx]
    report = {"features_a": int(n_feats[0]), "features_b": int(n_feats[1]),
              "descriptors_a": int(len(da)), "descriptors_b": int(len(db)),
              "matches": len(pairs), "correct": None, "correct_rate": None, "pairs": pairs,
              "ratio": args.ratio, "source": f"rtl ({args.backend})" if args.rtl else "golden"}
    if args.rtl:
        report["descriptor_engine"] = descriptor_summary(run)
    ok = None
    if H is not None:
        pa = np.array([[p[0], p[1]] for p in pairs]).reshape(-1, 2)
        pb = np.array([[p[2], p[3]] for p in pairs]).reshape(-1, 2)
        ok = correct_matches(pa, pb, H, tol=args.tol)
        report["correct"] = int(ok.sum())
        report["correct_rate"] = float(ok.mean()) if len(ok) else None
    msg = (f"{report['features_a']} / {report['features_b']} features ({len(da)} / {len(db)} descriptors), "
           f"{len(pairs)} matches")
    if ok is not None:
        rate = report["correct_rate"]
        msg += f", {report['correct']} correct ({100 * rate:.2f} %)" if rate is not None else ", 0 correct"
    print(msg)
    if args.json:
        write_json(args.json, report)
    if args.plot:
        plot_matches(args.plot, a, b, pairs, ok)
    return 0


# ---------------------------------------------------------------- simulate / fifo
BACKEND_NAMES = ("verilator", "pysim")


def _sim_setup(args, cfg):
    if args.backend not in BACKEND_NAMES:
        raise UserError(f"unknown backend {args.backend!r} (choose from {', '.join(BACKEND_NAMES)})")
    for out in (args.json, getattr(args, "vcd", None), args.plot):
        if out:
            check_writable(out)
    frames, notes = load_frames(args.inputs or [str(SAMPLE)], cfg.width, cfg.height, args.frames)
    for nt in notes:
        if nt["resized"]:
            print(f"{nt['input']}: resized to {cfg.width}x{cfg.height}")
    return frames, notes


def _run_system(args, cfg, frames, descriptors=False, params=None):
    from tqdm import tqdm

    from ..system import run_frames

    bar = tqdm(total=2, desc="simulate", unit="step", leave=False, disable=getattr(args, "quiet", False))
    bar.set_postfix_str(f"{args.backend}: {len(frames)} frame(s), building/simulating")
    try:
        run = run_frames(frames, cfg, backend=args.backend, vcd=getattr(args, "vcd", None), descriptors=descriptors,
                         params=params)
    except Exception as e:  # a missing simulator or a build failure is the user's environment
        from ..backends.verilator import VerilatorBuildError, VerilatorNotFound
        if isinstance(e, (VerilatorNotFound, VerilatorBuildError)):
            raise UserError(f"verilator: {str(e).splitlines()[0]}") from None
        raise
    bar.update(2)
    bar.close()
    if run.stop_reason != "done":
        raise UserError(f"simulation stopped early ({run.stop_reason}): raise the clocks' budget or check the design")
    return run


def _clock_line(cfg, run) -> str:
    hb, vb = cfg.blanking
    lost = sum(run.camera_lost)
    return (f"camera {cfg.width}x{cfg.height} + {hb} x {vb} blanking at {cfg.pixel_clock_hz / 1e6:.3f} MHz: "
            f"{run.fps:.2f} frames/s, {lost} camera pixel(s) lost; Kp {cfg.kp_hz / 1e6:g} MHz, "
            f"OriMag {cfg.orimag_hz / 1e6:g} MHz")


def _check_engine(cfg, params):
    from hdl.descriptor import check_params
    try:
        check_params(cfg, params)
    except ValueError as e:
        raise UserError(f"--descriptors: {e}") from None


def hardware_descriptors(recs: list, feats, desc) -> None:
    """Put the engine's records ``desc`` (DESCRIPTOR_DTYPE) into the feature records ``recs`` (of
    ``feats``): ``"orientation"`` (degrees) and ``"theta"`` (16-bit binary angle) of the dominant
    orientation and its ``"descriptor"`` (128 ints); ``"extra_orientations"`` / ``"extra_descriptors"``
    for the further peaks (``desc["rank"]`` 0 is the dominant one; ``desc`` is sorted by feature and rank)."""
    from ..system import FEATURE_FIELDS
    where = {tuple(int(f[k]) for k in FEATURE_FIELDS): i for i, f in enumerate(feats)}
    for d in desc:
        i = where.get(tuple(int(d[k]) for k in FEATURE_FIELDS))
        if i is None:
            continue
        r = recs[i]
        deg = round(float(d["theta"]) * 360.0 / 65536.0, 3)
        if d["rank"] == 0:
            r["orientation"], r["theta"], r["descriptor"] = deg, int(d["theta"]), d["desc"].tolist()
        else:
            r.setdefault("extra_orientations", []).append(deg)
            r.setdefault("extra_descriptors", []).append(d["desc"].tolist())


def descriptor_summary(run) -> dict:
    """The engine's figures for the JSON report: its monitors, cycles, and descriptors per second at the
    frame rate the run measured."""
    st = run.desc_status
    n = sum(len(d) for d in run.descriptors)
    return {"descriptors": n, "per_frame": [int(len(d)) for d in run.descriptors], "status": st,
            "cycles": run.desc_cycles,
            "descriptors_per_s": n / run.n_frames * run.fps if run.n_frames else 0.0,
            "nios_ii_descriptors_per_s": 1.0 / 11.7e-3}


def descriptor_line(run) -> str:
    s = descriptor_summary(run)
    st = s["status"]
    return (f"descriptor engine: {s['descriptors']} descriptors ({s['descriptors_per_s']:,.0f} per second at "
            f"{run.fps:.2f} frames/s; the paper's NIOS II: {s['nios_ii_descriptors_per_s']:.0f}), "
            f"{s['cycles']['work_per_descriptor']:.0f} cycles per descriptor at "
            f"{run.cfg.orimag_hz / 1e6:g} MHz, features dropped: {st['dropped_full']} (queue full) + "
            f"{st['dropped_late']} (late)")


def cmd_simulate(args):
    from tqdm import tqdm

    from golden.descriptor import descriptors

    from ..plots import plot_features
    from ..records import feature_records
    from ..system import compare, frame_report, golden_frames

    cfg = config_from_args(args)
    params = descriptor_params_from_args(args)
    frames, notes = _sim_setup(args, cfg)
    if args.descriptors:
        _check_engine(cfg, params)
    run = _run_system(args, cfg, frames, descriptors=args.descriptors, params=params)
    checks = compare(run, golden_frames(frames, cfg, run)) if args.check else [None] * len(frames)
    out_frames, first_recs = [], None
    for k in tqdm(range(len(frames)), desc="descriptors", unit="frame", leave=False):
        feats = run.features[k]
        idx, angles, _ = descriptors(run.orimag[k], feats, cfg, params)   # the software stage on the RTL's data
        recs = feature_records(feats, cfg, angles, idx)
        if args.descriptors:
            hardware_descriptors(recs, feats, run.descriptors[k])
        first_recs = recs if first_recs is None else first_recs
        out_frames.append(frame_report(run, k, recs, checks[k]))
        if args.descriptors:
            out_frames[-1]["descriptors"] = int(len(run.descriptors[k]))
    fps = run.fps
    for k, fr in enumerate(out_frames):
        status = "" if checks[k] is None else (
            (" matches golden" if checks[k]["intact"] else " damaged, matches golden's prefix")
            if checks[k]["matches_golden"] else f" DIFFERS from golden ({checks[k]['detail']})")
        print(f"frame {k}: {len(fr['features'])} features, FIFO max {fr['fifo_max_occupancy']}, "
              f"dropped {fr['fifo_overflows']}, camera pixels lost {fr['camera_overruns']}{status}")
    print(f"{args.backend}: {sum(run.cycles.values())} cycles {run.cycles} in {run.sim_s:.2f} s "
          f"({run.cycles_per_s:,.0f} cycles/s); {_clock_line(cfg, run)}")
    if args.descriptors:
        print(descriptor_line(run))
    report = {"inputs": notes, "width": cfg.width, "height": cfg.height, "backend": args.backend,
              "frames": out_frames, "wall_s": run.wall_s, "sim_s": run.sim_s, "build_s": run.build_s,
              "sim_cycles_per_s": run.cycles_per_s, "cycles": run.cycles, "clocks_hz": cfg.clocks,
              "fps": fps, "camera_overrun": run.camera_overrun, "kp_cycles": run.kp_status,
              "config": cfg.summary()}
    if args.descriptors:
        report["descriptor_engine"] = descriptor_summary(run)
    if args.json:
        write_json(args.json, report)
    if args.plot:
        plot_features(args.plot, frames[0], first_recs, title=f"frame 0: {len(first_recs)} features ({args.backend})")
    if args.check and not all(c["matches_golden"] for c in checks):
        print("siftrtl: RTL differs from the golden model", file=sys.stderr)
        return 1
    return 0


def cmd_fifo(args):
    from ..experiments.tables import PAPER
    from ..plots import plot_fifo

    probe = config_from_args(args)
    depths = parse_depths(args.depths, probe.octaves) if args.depths else probe.fifo_depths
    cfg = config_from_args(args, fifo_depths=depths)
    frames, notes = _sim_setup(args, cfg)
    run = _run_system(args, cfg, frames)
    overall = [max(fr[o] for fr in run.fifo_max) for o in range(cfg.octaves)]
    for k in range(len(frames)):
        print(f"frame {k}: max occupancy {run.fifo_max[k]}, overflows {run.fifo_drop[k]}")
    print(f"depths {list(depths)}: max occupancy {overall} over {len(frames)} frame(s) "
          f"(paper, 5 frames: {' / '.join(map(str, PAPER['fifo_max_occupancy']))}); overflow flags {run.fifo_overflow}, dropped {run.fifo_dropped}")
    print(_clock_line(cfg, run))
    report = {"inputs": notes, "depths": list(depths),
              "frames": [{"max_occupancy": run.fifo_max[k], "overflows": run.fifo_drop[k],
                          "camera_overruns": run.camera_lost[k]} for k in range(len(frames))],
              "clocks_hz": cfg.clocks, "fps": run.fps,
              "max_occupancy": overall, "max_occupancy_since_reset": run.fifo_max_total,
              "overflow": run.fifo_overflow, "dropped": run.fifo_dropped, "backend": args.backend,
              "paper_max_occupancy": PAPER["fifo_max_occupancy"]}
    if args.json:
        write_json(args.json, report)
    if args.plot:
        plot_fifo(args.plot, run, depths)
    return 0


# ---------------------------------------------------------------- bench
def cmd_bench(args):
    cfg = config_from_args(args)
    if args.what == "golden":
        from ..experiments.evaluate import bench_golden

        frame, _ = load_image(args.image or str(SAMPLE), cfg.width, cfg.height)
        r = bench_golden(frame, cfg, repeats=args.repeats)
        for k, v in r.items():
            print(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")
        if args.json:
            write_json(args.json, r)
        return 0
    if args.what == "sim":
        return _bench_sim(args, cfg)
    raise UserError(f"unknown benchmark {args.what!r}")


def _bench_sim(args, cfg):
    """The same whole design on the same frame under Verilator (full frame) and pysim (capped)."""
    from hdl.top import SiftTop, port_domains

    from ..backends import bench
    from ..system import run_frames, stimulus

    frame, _ = load_image(args.image or str(SAMPLE), cfg.width, cfg.height)
    run = run_frames([frame], cfg, backend="verilator")
    print(f"verilator full frame {cfg.width}x{cfg.height}: {run.sim_s:.2f} s simulation loop, "
          f"{run.wall_s:.2f} s wall incl. Verilog/harness I/O (build {run.build_s:.1f} s), "
          f"{sum(run.cycles.values())} cycles {run.cycles}")
    words, times = stimulus([frame], cfg)
    top = SiftTop(cfg)
    outputs = {f"orimag__{o}": None for o in range(cfg.octaves)} | {"features": None}
    rates = bench(top, {"camera": words}, outputs, cfg.clocks, port_domains=port_domains(cfg),
                  pysim_max_cycles=args.pysim_cycles, busy=["busy_pixel", "busy_kp", "busy_orimag"],
                  timed={"camera": times}, quiet_cycles=256)
    r = {"verilator_cycles_per_s": rates.get("verilator"), "pysim_cycles_per_s": rates.get("pysim"),
         "ratio": rates.get("ratio"), "verilator_frame_sim_s": run.sim_s, "verilator_frame_wall_s": run.wall_s,
         "frame": f"{cfg.width}x{cfg.height}", "pysim_cycles": args.pysim_cycles}
    if args.json:
        write_json(args.json, r)
    return 0


# ---------------------------------------------------------------- evaluate
def cmd_evaluate(args):
    from ..experiments.datasets import DEV_IMAGES, TEST_IMAGES
    from ..experiments.evaluate import RATIOS, evaluate, format_groups, format_table

    cfg = config_from_args(args)
    params = descriptor_params_from_args(args)
    for out in (args.json, args.plot):
        if out:
            check_writable(out)
    known = DEV_IMAGES if args.set_name == "dev" else tuple(TEST_IMAGES) + ("motorcycle",)
    images = list(args.images) if args.images else (list(known[:2]) if args.quick else None)
    for name in images or ():
        if name not in known:
            raise UserError(f"--images: {name!r} is not an image of the {args.set_name} set ({', '.join(known)})")
    transforms = None
    if args.quick:
        transforms = ["rot30", "scale0.8"] if args.set_name == "dev" else ["rot25", "persp", "lowlight"]
    ratios = tuple(args.ratio) if args.ratio else RATIOS
    for r in ratios:
        if not 0.0 < r <= 1.0:
            raise UserError(f"--ratio must be in (0, 1], got {r:g}")
    try:
        res = evaluate(args.set_name, images=images, transforms=transforms, cfg=cfg, params=params, ratios=ratios,
                       per_octave=args.per_octave)
    except ValueError as e:
        raise UserError(str(e)) from None
    n = len(res["pairs"])
    print(f"{args.set_name} set: {n} pairs, golden (= RTL) vs OpenCV SIFT at the same ratios, tol "
          f"{res['settings']['tol']:g} px")
    print(format_table(res))
    last = f"{ratios[-1]:g}"
    print(f"\nper transform, ratio {last}:")
    print(format_groups(res, last))
    print(f"\nper image, ratio {last}:")
    print(format_groups(res, last, key="per_image"))
    if args.json:
        write_json(args.json, res)
    if args.plot:
        from ..plots import plot_accuracy
        plot_accuracy(args.plot, res)
    return 0


def add_parsers(sub) -> None:
    """Register golden, match, simulate, fifo, bench and evaluate on the ``siftrtl`` subparsers."""
    g = sub.add_parser("golden", help="features of one image from the bit-exact golden model")
    g.add_argument("image", nargs="?", help="image file (default: the bundled sample photograph)")
    g.add_argument("--json", metavar="OUT", help="write the report as JSON")
    g.add_argument("--plot", metavar="OUT.png", help="draw the features on the frame")
    g.add_argument("--descriptors", action="store_true", help="include the 128-byte descriptors in the JSON")
    add_config(g)
    g.set_defaults(func=cmd_golden)

    m = sub.add_parser("match", help="descriptors of two images and their matches (FLANN kd-tree + ratio test)")
    m.add_argument("image_a")
    m.add_argument("image_b")
    m.add_argument("--homography", metavar="FILE",
                   help="3x3 matrix (numpy.savetxt text) mapping A's pixels to B's: counts correct matches")
    m.add_argument("--ratio", type=float, default=MATCH_RATIO,
                   help=f"Lowe's ratio test threshold (default {MATCH_RATIO})")
    m.add_argument("--tol", type=float, default=3.0, help="pixels within which a match is correct (default 3)")
    m.add_argument("--json", metavar="OUT")
    m.add_argument("--plot", metavar="OUT.png", help="A and B side by side with the matches (Fig. 11)")
    m.add_argument("--rtl", action="store_true",
                   help="match the simulated hardware's features and on-chip descriptors instead of golden's")
    m.add_argument("--backend", default="verilator", help="with --rtl: verilator (default) or pysim")
    add_config(m)
    m.set_defaults(func=cmd_match)

    for name, helptext in (("simulate", "cycle simulation of the whole pipeline (DoG, OriMag, Kp) on images/videos"),
                           ("fifo", "DoG->Kp FIFO occupancy over images/videos")):
        sp = sub.add_parser(name, help=helptext)
        sp.add_argument("inputs", nargs="*", metavar="IMAGE_OR_VIDEO",
                        help="images and/or videos (default: the bundled sample photograph)")
        sp.add_argument("--backend", default="verilator", help="verilator (default) or pysim")
        sp.add_argument("--frames", type=int, help="use at most N frames")
        sp.add_argument("--json", metavar="OUT")
        sp.add_argument("--plot", metavar="OUT.png",
                        help="simulate: features on the first frame; fifo: FIFO levels over time")
        if name == "simulate":
            sp.add_argument("--check", action="store_true",
                            help="compare every frame with the golden model; exit 1 on any difference")
            sp.add_argument("--vcd", metavar="OUT.vcd", help="write a waveform")
            sp.add_argument("--descriptors", action="store_true",
                            help="with the on-chip descriptor engine: each feature gets the hardware's "
                                 "orientation and 128-byte descriptor (--check compares them with golden)")
            sp.set_defaults(func=cmd_simulate)
        else:
            sp.add_argument("--depths", metavar="D0,D1,D2", help="FIFO depths (default 127,256,512)")
            sp.set_defaults(func=cmd_fifo)
        add_config(sp)

    b = sub.add_parser("bench", help="benchmarks that print figures (golden vs OpenCV; Verilator vs pysim)")
    b.add_argument("what", choices=["golden", "sim"],
                   help="golden: golden frame time vs OpenCV SIFT; sim: Verilator vs pysim on the whole design")
    b.add_argument("image", nargs="?")
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--pysim-cycles", type=int, default=20000,
                   help="sim: cycles (per domain, at most) of the capped pysim run (default 20000)")
    b.add_argument("--json", metavar="OUT")
    add_config(b)
    b.set_defaults(func=cmd_bench)

    e = sub.add_parser("evaluate", help="golden pipeline vs OpenCV SIFT at the same ratios, on the development "
                                        "set (tuning) or the held-out test set")
    e.add_argument("--set-name", choices=("dev", "test"), default="dev",
                   help="dev: the 35 pairs parameters are tuned on (default); test: the 83 held-out pairs "
                        "(README 'Accuracy'); never tune on it")
    e.add_argument("--quick", action="store_true", help="two images and two or three transforms of the set")
    e.add_argument("--images", nargs="+", metavar="NAME", help="only the pairs of these images of the set")
    e.add_argument("--ratio", type=float, action="append", metavar="R",
                   help="ratio test threshold (repeatable; default 0.6, 0.7 and 0.8)")
    e.add_argument("--per-octave", action="store_true", help="also count per octave of A's features (JSON)")
    e.add_argument("--json", metavar="OUT")
    e.add_argument("--plot", metavar="OUT.png", help="rates and correct matches per ratio, golden beside OpenCV")
    e.add_argument("--param", action="append", metavar="KEY=VALUE",
                   help="override a descriptor parameter of golden.descriptor.DescriptorParams (repeatable), "
                        "e.g. --param clamp=0.2 --param scale_region=1")
    add_config(e)
    e.set_defaults(func=cmd_evaluate)
