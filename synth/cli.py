"""``siftrtl verilog`` and ``siftrtl synth``: Verilog of a block, the Stratix II plan and the estimates.

Hook into the main parser with ``synth.cli.add_parsers(sub)`` (``sub`` = the ``add_subparsers``
object of ``sim.cli.build_parser``); each subcommand sets ``func`` like the others. Standalone:
``python -m synth.cli verilog --block gauss``.

User mistakes (unknown block or device, a block not written yet, an output that cannot be written)
raise :class:`sim.io.UserError`: one line, exit status 2, nothing half-written.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from sim.io import UserError, check_writable, write_json

# sim.cli is imported inside the functions: sim.cli's build_parser imports this module, and a
# module-level import either way round would be circular.

__all__ = ["add_parsers", "cmd_verilog", "cmd_synth", "main"]


def _block_arg(p, what, default="top"):
    from .verilog import BLOCKS

    p.add_argument("--block", default=default, metavar="NAME",
                   help=f"block to {what} (default {default}): " + ", ".join(BLOCKS))


def add_parsers(subparsers) -> None:
    """Register ``verilog`` and ``synth`` on an ``argparse`` subparsers object."""
    from sim.cli import _add_config

    from .platform import DEFAULT_DEVICE

    v = subparsers.add_parser("verilog", help="Verilog of the design or one block (Amaranth back end)",
                              description="Emit the Verilog of the whole pipeline (default) or one block; "
                                          "clock domains become ports (pixel_clk, kp_clk, orimag_clk, or "
                                          "clk for a single-domain block).")
    v.add_argument("-o", "--output", metavar="OUT.v", help="write here (default: standard output)")
    _block_arg(v, "emit")
    v.add_argument("--lint", action="store_true",
                   help="also run Verilator --lint-only -Wall (waivers in synth/verilog.py); exit 1 on a warning")
    _add_config(v)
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
    s.add_argument("--fmax-timeout", type=float, default=1800, metavar="S",
                   help="seconds of nextpnr per block before its post-placement estimate is reported "
                        "instead (default 1800)")
    s.add_argument("--no-plan", action="store_true", help="only the estimate, no Quartus plan")
    _block_arg(s, "build")
    s.add_argument("--device", default=DEFAULT_DEVICE, help=f"FPGA part (default and only: {DEFAULT_DEVICE})")
    _add_config(s)
    s.set_defaults(func=cmd_synth)


def cmd_verilog(args) -> int:
    from sim.cli import config_from_args

    from .verilog import emit, lint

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
    from sim.cli import config_from_args

    from .estimate import TABLE_BLOCKS, estimate, format_table
    from .platform import _check_dir, device, plan
    from .verilog import BlockUnavailable, build_block

    cfg = config_from_args(args)
    dev = device(args.device)                     # unknown part: one line, before any work
    out = _check_dir(args.out)                    # unwritable directory: one line, before any work
    want_est = args.estimate or args.fmax
    if want_est:
        check_writable(out / "estimate.json")
    if not args.no_plan:
        try:
            p = plan(cfg, out, block=args.block, part=dev.part)
        except BlockUnavailable as e:
            raise UserError(f"{e}; choose another with --block") from None
        print(f"{dev.part} plan of {args.block} in {out}: "
              + ", ".join(pathlib.Path(f).name for f in p["files"]))
        print(f"  run: cd {out} && sh build_{p['name']}.sh   (needs Quartus II with Stratix II support)"
              + ("; block ports are VIRTUAL_PINs" if p["virtual_pins"] else ""))
    elif not want_est:
        raise UserError("--no-plan without --estimate/--fmax leaves nothing to do")
    elif args.block != "top":
        probe = build_block(args.block, cfg)      # fail early on an unknown / missing block
        probe._MustUse__silence = True            # built to be checked, not elaborated
    if want_est:
        blocks = [*TABLE_BLOCKS, "top"] if args.block == "top" else [args.block]
        if args.fmax_timeout <= 0:
            raise UserError(f"--fmax-timeout must be > 0, got {args.fmax_timeout}")
        est = estimate(cfg, blocks, part=dev.part, fmax=args.fmax, fmax_timeout=args.fmax_timeout,
                       progress=lambda b: print(f"  synthesising {b} ...", file=sys.stderr, flush=True))
        print(format_table(est))
        write_json(out / "estimate.json", est)
        print(f"  wrote {out / 'estimate.json'}")
        if not est["blocks"]:
            raise UserError("no block could be estimated: " + "; ".join(est["skipped"].values()))
    return 0


def main(argv=None) -> int:
    """Standalone entry point with the same error handling as ``sim.cli.main``."""
    from golden.config import ConfigError

    p = argparse.ArgumentParser(prog="siftrtl", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True, metavar="SUBCOMMAND")
    add_parsers(sub)
    args = p.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ConfigError) as e:
        print(f"siftrtl: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
