"""``siftrtl reproduce`` and ``siftrtl sweep``: parsers and dispatch to :mod:`sim.experiments`."""

from __future__ import annotations

from golden.match import MATCH_RATIO

from ..experiments.common import make_config, out_dir
from ..experiments.explore import parse_cluster, plan
from ..experiments.tables import pct
from .options import (
    add_config,
    config_overrides_from_args,
    frame_size,
    parse_bits,
    parse_depth_list,
    positive_float,
    positive_int,
    ratio,
    workers,
)

__all__ = ["add_parsers", "cmd_reproduce", "cmd_sweep"]


def cmd_reproduce(args):
    # heavy: kept off `siftrtl --help`: sim.experiments.reproduce
    from ..experiments.reproduce import reproduce

    r = reproduce(args.out, quick=args.quick, workers=workers(args.workers), quiet=getattr(args, "quiet", False),
                  hd=args.hd, area=args.area)
    out = args.out
    kp = r["kp_cycles"]
    print(f"wrote {out}/report.md, {out}/report.json and plots in {r['wall_s']:.0f} s")
    print(f"FIFO max {r['fifo_max_occupancy']} (paper 11/28/50); Kp border {kp['border']}, non-candidate "
          f"{kp['noncandidate'] and round(kp['noncandidate'], 2)}, "
          f"stability {kp['stability_min']}-{kp['stability_max']}; "
          f"rate {pct(r['correct_match_rate']['0.6'])} (OpenCV {pct(r['opencv_correct_match_rate']['0.6'])}); "
          f"fps {r['fps']}; RTL == golden: {r['rtl_equals_golden_all']}")
    return 0 if r["rtl_equals_golden_all"] else 1


def cmd_sweep(args):
    """The sweeps are SPACEs (``sim/experiments/spaces/{fifo-depth,dog-bits}.toml``) run by explore."""
    # heavy: kept off `siftrtl --help`: sim.experiments.sweep
    from ..experiments.sweep import bits_space, fifo_space, sweep_dog_bits, sweep_fifo_depth

    cluster = args.cluster or f"local:{workers(args.workers)}"
    parse_cluster(cluster)
    w, h = args.size
    base = config_overrides_from_args(args)
    make_config(**{**base, "width": w, "height": h})      # a bad size: one line, before any work
    if args.what == "fifo-depth":
        depths = parse_depth_list(args.depths)
        plan(fifo_space(w, h, depths, args.frames, args.pixel_hz, base))     # every mistake before any output
    else:
        bits = parse_bits(args.bits)
        plan(bits_space(w, h, bits, args.quick, args.ratio, base))
    out = out_dir(args.out)
    if args.what == "fifo-depth":
        sweep_fifo_depth(out, w, h, depths, frames=args.frames, pixel_hz=args.pixel_hz, cluster=cluster, base=base)
    else:
        sweep_dog_bits(out, w, h, bits, quick=args.quick, ratio=args.ratio, cluster=cluster, base=base)
    return 0


def add_parsers(sub) -> None:
    """Register ``reproduce`` and ``sweep`` on the ``siftrtl`` subparsers."""
    r = sub.add_parser("reproduce", help="the paper's tables and figures (Table I, FIFOs, Kp, accuracy, fps)")
    r.add_argument("--out", default="reproduce", metavar="DIR", help="output directory (default ./reproduce)")
    r.add_argument("--quick", action="store_true",
                   help="small inputs (64x48 FIFO frames, 2 images x 2 transforms, no 640x480): a few minutes")
    r.add_argument("--workers", type=positive_int, default=1, help="processes for the accuracy runs (default 1)")
    r.add_argument("--hd", action="store_true", help="also 1280x720 (the hd720 preset) in the throughput table")
    r.add_argument("--area", action="store_true",
                   help="Yosys area estimate of the whole design at each resolution (slow: minutes each)")
    r.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("sweep", help="parameter sweeps: fifo-depth (Verilator) or dog-bits (golden); "
                                     "shortcuts for `siftrtl explore fifo-depth|dog-bits`")
    s.add_argument("what", choices=["fifo-depth", "dog-bits"])
    s.add_argument("--depths", default="16,32,64,127:256:512",
                   help="fifo-depth points, comma-separated; each D (all octaves) or D0:D1:D2 "
                        "(default 16,32,64,127:256:512)")
    s.add_argument("--frames", type=positive_int,
                   help="fifo-depth: frames (photographs, noise, brick, checkerboard, cycled)")
    s.add_argument("--bits", default="3,4,5,6,7,8,s9", help="dog-bits points: N unsigned, sN signed (default 3..8,s9)")
    s.add_argument("--quick", action="store_true", help="dog-bits: 2 images x 2 transforms")
    s.add_argument("--ratio", type=ratio, default=MATCH_RATIO,
                   help=f"dog-bits ratio test, in (0, 1) (default {MATCH_RATIO})")
    s.add_argument("--size", type=frame_size, default="320x240", metavar="WxH", help="frame size (default 320x240)")
    s.add_argument("--pixel-hz", type=positive_float,
                   help="fifo-depth: pixel clock (default: the sensor timing's, (w + h_blank)·(h + v_blank)·fps)")
    s.add_argument("--workers", type=positive_int, default=1, help="Dask workers on this machine (default 1)")
    s.add_argument("--cluster", metavar="ADDRESS|local[:N]", help="as explore --cluster (overrides --workers)")
    s.add_argument("--out", default="sweep", metavar="DIR", help="output directory (default ./sweep)")
    add_config(s)
    s.set_defaults(func=cmd_sweep)
