"""``siftrtl explore SPACE``: parser and dispatch to :mod:`sim.experiments.explore`."""

from __future__ import annotations

import signal
import sys
import threading

from golden.config import SiftConfig

from ..experiments.explore import MEASUREMENTS, explore, load_space, space_names
from ..io import UserError
from .options import nonneg_int, parse_key_values, positive_int

__all__ = ["add_parsers", "cmd_explore"]


def cmd_explore(args):
    sets = parse_key_values(args.set, SiftConfig, "--set", "parameter")
    measure = None
    if args.measure:
        measure = [m.strip() for m in args.measure.split(",") if m.strip()]
        bad = [m for m in measure if m not in MEASUREMENTS]
        if bad or not measure:
            raise UserError(f"--measure: unknown {', '.join(bad) or 'empty list'} (known: {', '.join(MEASUREMENTS)})")
    space = load_space(args.space, sets=sets, measure=measure, images=args.images, frames=args.frames,
                       batch=args.batch, quick=args.quick)
    def _term(signum, frame):          # `kill PID`: stop like Ctrl-C, closing the cluster's workers
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    prev = signal.signal(signal.SIGTERM, _term) if main_thread else None
    try:
        r = explore(space, args.out, cluster=args.cluster, progress=not args.no_progress)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, prev)
    rate = f", {r['points_per_minute']:.2f} points/min" if r["points_per_minute"] else ""
    print(f"{space.name}: {r['points']} points, {r['skipped']} already in {args.out}/results.jsonl, "
          f"{r['measured']} measured ({r['tasks']} tasks) in {r['wall_s']:.0f} s on {r['workers']} worker(s){rate}")
    print(f"wrote {args.out}/results.jsonl, " + ", ".join(f"{args.out}/{o}" for o in r["outputs"]))
    if r["failed"]:
        first = next(iter(r["failed"].items()))
        print(f"siftrtl: {len(r['failed'])} point(s) failed (rerun to retry them); first: {first[0]}: {first[1]}",
              file=sys.stderr)
        return 1
    return 0


def add_parsers(sub) -> None:
    """Register ``explore`` on the ``siftrtl`` subparsers."""
    e = sub.add_parser("explore", help="design-space exploration (accuracy, area, cycles, throughput) on Dask",
                       description="Measure every point of a SPACE (TOML: [grid] lists expanded as a product, "
                                   "[[point]] tables) on a Dask cluster; results in DIR/results.jsonl, the Pareto "
                                   "front in DIR/pareto.png and DIR/pareto.md. A rerun skips the points already "
                                   "measured.")
    e.add_argument("space", metavar="SPACE",
                   help="a SPACE TOML file, or a bundled one: " + ", ".join(space_names()))
    e.add_argument("--images", nargs="+", metavar="IMAGE",
                   help="frames of the cycle measurement: bundled names (coffee, camera, ..., brick), noise, "
                        "checker, or image/video files (default: the five photographs)")
    e.add_argument("--frames", type=positive_int, help="cycle measurement: N frames, cycling through --images "
                                              "(default: each image once, every frame of a video)")
    e.add_argument("--batch", type=nonneg_int,
                   help="cycle measurement: frames per Verilator run / task (0: all; default 5)")
    e.add_argument("--quick", action="store_true", help="accuracy on 2 images x 2 transforms instead of the 35 pairs")
    e.add_argument("--measure", metavar="LIST", help="comma-separated subset of accuracy,area,cycles,throughput "
                                                     "(default: the SPACE's measure, or all)")
    e.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="a SiftConfig field for every point, before its grid / point fields (repeatable)")
    e.add_argument("--out", default="explore", metavar="DIR", help="output directory (default ./explore)")
    e.add_argument("--cluster", metavar="ADDRESS|local[:N]",
                   help="local (one worker per core, the default), local:N, or a Dask scheduler tcp://HOST:PORT")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_explore)
