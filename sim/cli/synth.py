"""``siftrtl verilog`` and ``siftrtl synth``: parsers and dispatch to :mod:`synth` (Verilog of a block,
the Stratix II plan and the estimates).

User mistakes (unknown block or device, a block not written yet, an output that cannot be written)
raise :class:`synth.errors.SynthError` or :class:`sim.io.UserError`; :func:`sim.cli.main.main` prints
either as one line with exit status 2, and nothing is half-written.
"""

from __future__ import annotations

import pathlib
import sys

from synth.estimate import TABLE_BLOCKS, estimate, format_table
from synth.files import atomic_dir
from synth.platform import DEFAULT_DEVICE, check_dir, device, plan
from synth.progress import BlockProgress
from synth.verilog import BLOCKS, BlockUnavailable, block_exists, emit, lint

from ..io import UserError, check_writable, write_json
from .options import add_config, config_from_args, positive_float

__all__ = ["add_parsers", "cmd_verilog", "cmd_synth"]


def _block_arg(p, what, default="top"):
    p.add_argument("--block", default=default, metavar="NAME",
                   help=f"block to {what} (default {default}): " + ", ".join(BLOCKS))


def add_parsers(subparsers) -> None:
    """Register ``verilog`` and ``synth`` on an ``argparse`` subparsers object."""
    v = subparsers.add_parser("verilog", help="Verilog of the design or one block (Amaranth back end)",
                              description="Emit the Verilog of the whole pipeline (default) or one block; "
                                          "clock domains become ports (pixel_clk, kp_clk, orimag_clk, or "
                                          "clk for a single-domain block).")
    v.add_argument("-o", "--output", metavar="OUT.v", help="write here (default: standard output)")
    _block_arg(v, "emit")
    v.add_argument("--lint", action="store_true",
                   help="also run Verilator --lint-only -Wall (waivers in synth/verilog.py); exit 1 on a warning")
    add_config(v)
    v.set_defaults(func=cmd_verilog)

    s = subparsers.add_parser("synth", help="Quartus plan for the Stratix II EP2S60 and open-tool estimates",
                              description="Write the Quartus build plan (Verilog, .qsf, .sdc, build script) "
                                          "for the paper's EP2S60F672C3 without running Quartus; with "
                                          "--estimate also synthesise with Yosys (synth_intel_alm, Cyclone V "
                                          "as a Stratix II proxy) and print the area against the device "
                                          "(also written to DIR/estimate.json).")
    s.add_argument("--out", default="build", metavar="DIR", help="output directory (default: build)")
    s.add_argument("--estimate", action="store_true",
                   help="Yosys area estimate: the block, or with --block top the paper's Table II rows "
                        "(dog, orimag, kp) and the whole design")
    s.add_argument("--fmax", action="store_true",
                   help="add an Fmax proxy per clock from nextpnr-ecp5 (ECP5 85k; not a Stratix II figure); "
                        "implies --estimate")
    s.add_argument("--fmax-timeout", type=positive_float, default=1800, metavar="S",
                   help="seconds of nextpnr per block before its post-placement estimate is reported "
                        "instead (default 1800)")
    s.add_argument("--no-plan", action="store_true", help="only the estimate, no Quartus plan")
    _block_arg(s, "build")
    s.add_argument("--device", default=DEFAULT_DEVICE, help=f"FPGA part (default and only: {DEFAULT_DEVICE})")
    add_config(s)
    s.set_defaults(func=cmd_synth)


def cmd_verilog(args) -> int:
    cfg = config_from_args(args)
    if args.output:
        check_writable(args.output)
    text = emit(args.block, cfg, args.output)
    if args.output:
        print(f"{args.output}: {args.block}, {text.count(chr(10))} lines", file=sys.stderr)
    else:
        sys.stdout.write(text)
    if args.lint:
        warnings = lint(text)
        for w in warnings:
            print(f"lint: {w}", file=sys.stderr)
        print(f"lint: {len(warnings)} warning(s) after waivers", file=sys.stderr)
        return 1 if warnings else 0
    return 0


def cmd_synth(args) -> int:
    cfg = config_from_args(args)
    dev = device(args.device)                     # unknown part: one line, before any work
    block_exists(args.block)                      # unknown / missing block: likewise, before the directory
    want_est = args.estimate or args.fmax
    if args.no_plan and not want_est:
        raise UserError("--no-plan without --estimate/--fmax leaves nothing to do")
    if want_est and args.fmax_timeout <= 0:
        raise UserError(f"--fmax-timeout must be > 0, got {args.fmax_timeout}")
    out = check_dir(args.out)                     # unwritable directory: one line, before any work
    # Built in a temporary directory renamed into place at the end: a failure leaves no empty or
    # half-filled DIR (an existing DIR gets the new files only then).
    with atomic_dir(out) as tmp:
        if not args.no_plan:
            try:
                p = plan(cfg, tmp, block=args.block, part=dev.part)
            except BlockUnavailable as e:
                raise UserError(f"{e}; choose another with --block") from None
            print(f"{dev.part} plan of {args.block} in {out}: "
                  + ", ".join(pathlib.Path(f).name for f in p["files"]))
            print(f"  run: cd {out} && sh build_{p['name']}.sh   (needs Quartus II with Stratix II support)"
                  + ("; block ports are VIRTUAL_PINs" if p["virtual_pins"] else ""))
        if want_est:
            blocks = [*TABLE_BLOCKS, "top"] if args.block == "top" else [args.block]
            with BlockProgress(blocks, desc="estimate", disable=getattr(args, "quiet", False)) as progress:
                est = estimate(cfg, blocks, part=dev.part, fmax=args.fmax, fmax_timeout=args.fmax_timeout,
                               progress=progress)
            print(format_table(est))
            if not est["blocks"]:
                raise UserError("no block could be estimated: " + "; ".join(est["skipped"].values()))
            write_json(tmp / "estimate.json", est)
    if want_est:
        print(f"  wrote {out / 'estimate.json'}")
    return 0
