"""The Stratix II platform (the paper's EP2S60F672C3, V-B, Table II, and the larger EP2S90/130/180), the
fit of an area estimate on each, and the Quartus build plan.

:func:`plan` writes what Quartus needs to build any siftrtl block for a Stratix II, without running
Quartus (``do_build=False``): ``<name>.v``, ``<name>.qsf`` (device, TimeQuest, the SDC), ``<name>.sdc``
(:func:`sdc_constraints`: one ``create_clock`` per clock domain at the configured frequency of
``cfg.clocks``, a false path from the reset pin, input delays of the camera bus against the pixel clock,
and the clock-domain crossings path by path, :func:`cdc_constraints`), ``build_<name>.sh`` and
``<name>.srf`` (suppressed messages). Run ``sh build_<name>.sh`` where Quartus II (13.0sp1 is the last
release with Stratix II) is installed.

Fit: :func:`device_fit` checks an area estimate (:mod:`synth.estimate`: ALUTs, registers, its memories,
18x18 multipliers, and the plan's I/O bits) against one device, packing the memories into that device's
M512/M4K/M-RAM blocks (:func:`synth.estimate.pack_memories`); :func:`fit_table` does it for every device
of :data:`DEVICES`, :func:`smallest_device` picks the smallest that holds it. Given an estimate,
:func:`plan` takes that device for ``part="auto"`` and refuses a part that is too small (:class:`NoFit`,
one line with the numbers).

Choices, and why
----------------
* **Pinout.** The paper's board (a development kit with four CMOS cameras on a robot, Fig. 12) is
  not documented, so no pin is known. Every port of the block becomes a placeholder resource named
  after the port (``port_i__payload``, ``port_o__valid``...) whose pins are called ``PLACEHOLDER_*``;
  the ``.qsf`` gets *no* location assignment for them (Quartus' fitter places unassigned pins
  itself) and lists them in a comment to be replaced by the board's pins. When a block has more
  port bits than the package has user I/O (492 on the F672), the data ports are made ``VIRTUAL_PIN``s,
  the usual way to fit a core without its board. The three clocks and the reset are placeholders too.
* **I/O buffers.** Amaranth's AlteraPlatform wraps every pin in ``altiobuf_in/out/bidir``; the
  ALTIOBUF megafunction exists for Stratix III / Cyclone III and later, not for Stratix II, whose
  Quartus rejects it. :meth:`StratixIIPlatform.get_io_buffer` returns Amaranth's generic buffers
  instead (plain Verilog: an input is a wire, an output a continuous assignment), which any Quartus
  maps onto the IOE. DDR buffers are not needed (the camera and the feature bus are single rate).
* **Synchronizers.** For the same reason (``altera_std_synchronizer`` is a newer-Quartus library
  module) the FF synchronizers of the reset and of Amaranth's AsyncFIFO are Amaranth's generic
  flip-flop chains; the exceptions that megafunction would carry are the SDC's, crossing by crossing
  (:data:`CUT_CROSSINGS`, :data:`BOUNDED_CROSSINGS`). There is no ``set_clock_groups``: Quartus II 13.0's
  ``set_max_skew`` obeys clock groups and false paths, which would drop the Gray pointers' skew bounds.
* **Reset.** One active-low placeholder pin ``rst_n``, synchronised into each domain
  (``ResetSynchronizer``), with a false path from the pin.
* **Camera bus.** The ``camera`` ports (pixel domain) get ``set_input_delay`` against the pixel clock
  from the OV7725's output timing (:data:`CAMERA_SETUP_NS`, :data:`CAMERA_HOLD_NS`).
* **Single blocks.** A block other than ``top`` runs in one domain (``synth.verilog.BLOCKS``:
  DoG/Gaussian in ``pixel``, CORDIC/OriMag in ``orimag``, Kp in ``kp``); its ``sync`` domain is
  renamed to that one, so its registers are constrained at that domain's frequency, and its SDC has no
  crossing lines. All three clocks are always present so that every plan has the same clock pins.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re

from amaranth.build import Attrs, Clock, Pins, PinsN, Resource
from amaranth.hdl import DomainRenamer, Elaboratable, Module, Value
from amaranth.lib import io, wiring
from amaranth.lib.cdc import AsyncFFSynchronizer, FFSynchronizer
from amaranth.vendor import AlteraPlatform

from golden.config import DEFAULT
from hdl.clocking import ClockedTop

from .errors import SynthError
from .files import atomic_dir, atomic_output, check_dir
from .memories import RAM_KINDS, pack_memories
from .verilog import BLOCKS, build_block

__all__ = ["Device", "DEVICES", "DEFAULT_DEVICE", "DOMAINS", "StratixIIPlatform", "device", "plan",
           "read_sdc_clocks", "check_dir", "cdc_constraints", "sdc_constraints", "reset_constraints",
           "camera_constraints", "CUT_CROSSINGS", "BOUNDED_CROSSINGS", "CAMERA_SETUP_NS", "CAMERA_HOLD_NS",
           "NoFit", "device_fit", "fit_table", "block_io_bits", "smallest_device", "shortfall", "format_fit",
           "FIT_RESOURCES"]


@dataclasses.dataclass(frozen=True)
class Device:
    """Capacity of one FPGA, the one place the flow's percentages and fits come from."""

    part: str            #: full ordering code, e.g. EP2S60F672C3
    family: str
    device: str          #: AlteraPlatform.device
    package: str         #: AlteraPlatform.package
    speed: str           #: AlteraPlatform.speed
    aluts: int
    registers: int       #: two per ALM, i.e. as many as ALUTs
    ram_bits: int        #: M512 + M4K + M-RAM, parity bits included (the datasheet's total)
    m512: int
    m4k: int
    mram: int
    mult18: int          #: 18x18 multipliers of the DSP blocks (4 per block)
    user_io: int         #: user I/O pins of this package


#: The Stratix II parts a plan can target, smallest first. Every figure is from the Stratix II Device
#: Handbook, vol. 1, chapter 1 ("Introduction"): table 1-1, "Stratix II FPGA Family Features" (ALMs, two
#: registers each; ALUTs; M512, M4K and M-RAM blocks; total RAM bits, which equals 576 x M512 + 4,608 x M4K
#: + 589,824 x M-RAM for each part; DSP blocks, four 18x18 multipliers each), and the chapter's table of
#: package options and user I/O pin counts. The EP2S60F672C3 is the paper's device (V-B, Table II); the
#: larger three are taken in their 1020-pin FineLine BGA, the one package all three share, at the
#: fastest speed grade, C3, like the paper's part.
DEVICES = {
    # EP2S60: 24,176 ALMs, 48,352 ALUTs; 329 M512, 255 M4K, 2 M-RAM, 2,544,192 bits; 36 DSP blocks; F672 492 I/O.
    "EP2S60F672C3": Device("EP2S60F672C3", "Stratix II", "EP2S60", "F672", "C3",
                           aluts=48_352, registers=48_352, ram_bits=2_544_192,
                           m512=329, m4k=255, mram=2, mult18=144, user_io=492),
    # EP2S90: 36,384 ALMs, 72,768 ALUTs; 488 M512, 408 M4K, 4 M-RAM, 4,520,448 bits; 48 DSP blocks; F1020 758 I/O.
    "EP2S90F1020C3": Device("EP2S90F1020C3", "Stratix II", "EP2S90", "F1020", "C3",
                            aluts=72_768, registers=72_768, ram_bits=4_520_448,
                            m512=488, m4k=408, mram=4, mult18=192, user_io=758),
    # EP2S130: 53,016 ALMs, 106,032 ALUTs; 699 M512, 609 M4K, 6 M-RAM, 6,747,840 bits; 63 DSP blocks; F1020 742 I/O.
    "EP2S130F1020C3": Device("EP2S130F1020C3", "Stratix II", "EP2S130", "F1020", "C3",
                             aluts=106_032, registers=106_032, ram_bits=6_747_840,
                             m512=699, m4k=609, mram=6, mult18=252, user_io=742),
    # EP2S180: 71,760 ALMs, 143,520 ALUTs; 930 M512, 768 M4K, 9 M-RAM, 9,383,040 bits; 96 DSP blocks; F1020 742 I/O.
    "EP2S180F1020C3": Device("EP2S180F1020C3", "Stratix II", "EP2S180", "F1020", "C3",
                             aluts=143_520, registers=143_520, ram_bits=9_383_040,
                             m512=930, m4k=768, mram=9, mult18=384, user_io=742),
}
DEFAULT_DEVICE = "EP2S60F672C3"

#: The clock domains of the top level (``hdl.top``); cfg.clocks gives their frequencies.
DOMAINS = ("pixel", "kp", "orimag")


def device(part: str = DEFAULT_DEVICE) -> Device:
    """The :class:`Device` of ``part`` (case-insensitive); :class:`SynthError` for any other part."""
    key = str(part).strip().upper()
    if key not in DEVICES:
        raise SynthError(f"unknown device {part!r} (supported: {', '.join(DEVICES)}, or auto)")
    return DEVICES[key]


_QSF = r"""
    # {{autogenerated}}
    # Stratix II plan of siftrtl (synth/platform.py). Pin locations are NOT assigned: the paper's
    # board pinout is unknown; the fitter places the pins below. Replace with the board's pins:
    {% for port_name, pin_name, attrs in platform.iter_port_constraints_bits() -%}
    #   set_location_assignment -to {{port_name|tcl_quote}} PIN_<board pin>   ;# {{pin_name}}
    {% endfor %}
    {% if get_override("nproc") -%}
        set_global_assignment -name NUM_PARALLEL_PROCESSORS {{get_override("nproc")}}
    {% endif %}
    set_global_assignment -name FAMILY {{platform.family|tcl_quote}}
    set_global_assignment -name DEVICE {{platform.device}}{{platform.package}}{{platform.speed}}{{platform.suffix}}
    set_global_assignment -name TOP_LEVEL_ENTITY {{name}}
    set_global_assignment -name VERILOG_FILE {{name}}.v
    {% for file in platform.iter_files(".v") -%}
        set_global_assignment -name VERILOG_FILE {{file|tcl_quote}}
    {% endfor %}
    set_global_assignment -name USE_TIMEQUEST_TIMING_ANALYZER ON
    set_global_assignment -name SDC_FILE {{name}}.sdc
    {% for port_name, pin_name, attrs in platform.iter_port_constraints_bits() -%}
        {% for key, value in attrs.items() -%}
            set_instance_assignment -to {{port_name|tcl_quote}} -name {{key}} {{value|tcl_quote}}
        {% endfor %}
    {% endfor %}
    {% if platform.virtual_pins -%}
    # more port bits than user I/O pins (or asked for): the block's ports are virtual pins
    {% for port_name, pin_name, attrs in platform.iter_port_constraints_bits() -%}
        {% if port_name.startswith("port_") -%}
            set_instance_assignment -name VIRTUAL_PIN ON -to {{port_name|tcl_quote}}
        {% endif %}
    {% endfor %}
    {% endif %}
    {{get_override("add_settings")|default("# (add_settings placeholder)")}}
"""

_SDC = r"""
    # {{autogenerated}}
    # One clock per domain at its configured frequency (SiftConfig.clocks). No set_clock_groups: the paths
    # between the domains are cut or bounded one by one below (synth/platform.py: sdc_constraints).
    {% for port, frequency in platform.iter_port_clock_constraints() -%}
        {% set clock = port.name|tcl_quote -%}
        create_clock -name {{clock}} -period {{"%.6f"|format(1000000000/frequency)}} [get_ports {{clock}}]
    {% endfor %}
    {{get_override("add_constraints")|default("# (add_constraints placeholder)")}}
"""


class StratixIIPlatform(AlteraPlatform):
    """An Altera Stratix II of :data:`DEVICES` (default the paper's EP2S60F672C3) with placeholder pins
    (see the module docstring)."""

    device = "EP2S60"
    package = "F672"
    speed = "C3"
    family = "Stratix II"
    default_clk = None          # the clocks are the three domains, made by _Board
    virtual_pins = False        # set by :func:`plan`: block ports as VIRTUAL_PIN (qsf)
    resources = []              # added per design by :func:`plan` (clocks, reset, block ports)
    connectors = []

    quartus_file_templates = {
        **{k: v for k, v in AlteraPlatform.quartus_file_templates.items()
           if k not in ("{{name}}.qsf", "{{name}}.sdc")},
        "{{name}}.qsf": _QSF,
        "{{name}}.sdc": _SDC,
    }

    def __init__(self, part: str = DEFAULT_DEVICE):
        dev = device(part)
        self.device, self.package, self.speed = dev.device, dev.package, dev.speed
        self.part = dev
        super().__init__(toolchain="Quartus")

    # Generic buffers, no altiobuf_* (not available for Stratix II).
    def get_io_buffer(self, buffer):
        if isinstance(buffer, io.DDRBuffer):
            raise NotImplementedError("DDR I/O is not used by siftrtl and not provided on Stratix II")
        return type(buffer).elaborate(buffer, None)

    # Generic FF chains, no altera_std_synchronizer (see the module docstring).
    def get_ff_sync(self, ff_sync):
        return FFSynchronizer.elaborate(ff_sync, None)

    def get_async_ff_sync(self, async_ff_sync):
        return AsyncFFSynchronizer.elaborate(async_ff_sync, None)


# ------------------------------------------------------------------------------------------ board
def _port_name(path) -> str:
    return "port_" + "__".join(str(p) for p in path)


def _port_members(component):
    """``(resource name, direction 'i'/'o', width, value)`` for every port of ``component``."""
    out = []
    for path, member, value in component.signature.flatten(component):
        v = Value.cast(value)
        out.append((_port_name(path), "i" if member.flow == wiring.In else "o", len(v), v))
    return out


def _resources(cfg, ports):
    res = []
    for dom in DOMAINS:
        res.append(Resource(f"clk_{dom}", 0, Pins(f"PLACEHOLDER_CLK_{dom.upper()}", dir="i"),
                            Clock(cfg.clocks[dom]), Attrs(IO_STANDARD="3.3-V LVTTL")))
    res.append(Resource("rst_n", 0, PinsN("PLACEHOLDER_RST_N", dir="i"), Attrs(IO_STANDARD="3.3-V LVTTL")))
    for name, d, width, _ in ports:
        pins = " ".join(f"PLACEHOLDER_{name.upper()}_{k}" for k in range(width))
        res.append(Resource(name, 0, Pins(pins, dir=d), Attrs(IO_STANDARD="3.3-V LVTTL")))
    return res


class _Board(Elaboratable):
    """The three clock domains from their pins, the reset pin through the design's reset synchronisers
    (:class:`hdl.clocking.ClockedTop`, the same the simulators use), and the block on placeholder pins."""

    def __init__(self, component, sync_domain):
        self.component = component
        self.sync_domain = sync_domain
        self.ports = _port_members(component)

    def elaborate(self, platform):
        m = Module()
        rst = platform.request("rst_n", 0, dir="-")
        m.submodules.rst_buf = rst_buf = io.Buffer("i", rst)
        dut = self.component
        if self.sync_domain is not None:
            dut = DomainRenamer({"sync": self.sync_domain})(dut)
        m.submodules.clocked = clocked = ClockedTop(dut, DOMAINS)
        m.d.comb += clocked.rst.eq(rst_buf.i)
        for dom in DOMAINS:
            clk = platform.request(f"clk_{dom}", 0, dir="-")
            m.submodules[f"clk_{dom}_buf"] = buf = io.Buffer("i", clk)
            m.d.comb += getattr(clocked, clocked.clk_names[dom]).eq(buf.i)
        outer = {_port_name(path): value for path, _, value in clocked.signature.flatten(clocked)}
        for name, d, width, _ in self.ports:
            pin = platform.request(name, 0, dir="-")
            m.submodules[f"{name}_buf"] = buf = io.Buffer(d, pin)
            if d == "i":
                m.d.comb += outer[name].eq(buf.i)
            else:
                m.d.comb += buf.o.eq(outer[name])
        return m


def block_io_bits(block, cfg=None) -> int:
    """The I/O bits a plan of ``block`` (a :data:`synth.verilog.BLOCKS` name or a component) has: every
    port bit, the three clocks and the reset (what :func:`plan` counts against the package's user I/O)."""
    component = build_block(block, cfg) if isinstance(block, str) else block
    if isinstance(block, str):
        component._MustUse__silence = True      # built for its ports only: no UnusedElaboratable warning
    return sum(w for _, _, w, _ in _port_members(component)) + len(DOMAINS) + 1


def plan(cfg=None, out_dir="build", *, block="top", part: str = DEFAULT_DEVICE, name=None,
         virtual_pins="auto", domain=None, need=None):
    """Write the Quartus build plan of ``block`` for ``part`` into ``out_dir``; return the file paths.

    ``block`` is a :data:`synth.verilog.BLOCKS` name or a ``wiring.Component``; for the latter,
    ``domain`` (one of DOMAINS) is where its ``sync`` logic runs (None: it uses the three by name).
    ``virtual_pins``: ``"auto"`` (when the ports exceed the package's user I/O), True or False.
    ``need``: the block's area estimate (an :func:`synth.estimate.estimate` result or one of its rows);
    with it, ``part="auto"`` takes the :func:`smallest_device` that holds it, and an explicit part that
    does not hold it is refused (:class:`NoFit`, one line with the numbers) before anything is written.
    ``part="auto"`` without ``need`` is a :class:`SynthError`. Raises :class:`SynthError` for an unknown
    part and :class:`OutputError` for an ``out_dir`` that cannot be written; ``out_dir`` (new or not) gets
    the files only when all are written."""
    cfg = DEFAULT if cfg is None else cfg
    auto = str(part).strip().lower() == "auto"
    if auto and need is None:
        raise SynthError("device auto needs an area estimate to choose from (siftrtl synth --estimate)")
    if not auto:
        device(part)                        # unknown part -> SynthError before any work
    if need is not None:
        need = _need(need)                  # a malformed estimate -> SynthError before any work
    out = check_dir(out_dir)                # creates nothing: a failure below leaves no directory
    if isinstance(block, str):
        component, sync_domain = build_block(block, cfg), BLOCKS[block].domain
        name = name or f"sift_{block}"
    else:
        if domain is not None and domain not in DOMAINS:
            raise SynthError(f"domain must be one of {', '.join(DOMAINS)}, got {domain!r}")
        component, sync_domain = block, domain
        name = name or "sift_top"
    io_bits = sum(w for _, _, w, _ in _port_members(component)) + len(DOMAINS) + 1
    fit = None
    if need is not None:
        need = dict(need, io_bits=io_bits, virtual_pins=virtual_pins == "auto" or bool(virtual_pins))
        part = smallest_device(need).part if auto else part
        fit = device_fit(need, part)
        if not fit["fits"]:
            component._MustUse__silence = True  # refused before elaboration: no UnusedElaboratable warning
            raise NoFit(shortfall(fit, need))
    board = _Board(component, sync_domain)
    platform = StratixIIPlatform(part)
    platform.add_resources(_resources(cfg, board.ports))
    virtual = io_bits > platform.part.user_io if virtual_pins == "auto" else bool(virtual_pins)
    platform.virtual_pins = virtual
    settings = [f"# {io_bits} I/O bits of {platform.part.user_io} user I/O pins on {platform.part.part}"]
    if fit is not None:
        settings.append("# device " + ("chosen: the smallest Stratix II that holds" if auto else "checked against")
                        + " the area estimate: " + _fit_summary(fit))
    names = [n for n, _, _, _ in board.ports]
    constraints = sdc_constraints(cfg, camera=any(n.startswith(CAMERA_PORTS.rstrip("*")) for n in names),
                                  crossings=sync_domain is None, snapshot="port_kp_stats" in names)
    build_plan = platform.build(board, name=name, do_build=False, add_settings="\n".join(settings),
                                add_constraints=constraints)
    _check_plan(build_plan.files, name, cfg, platform)     # before anything is written
    with atomic_dir(out) as tmp:
        _extract(build_plan, tmp)
    return {"name": name, "dir": out, "files": sorted(str(out / f) for f in build_plan.files),
            "device": platform.part.part, "fit": fit, "io_bits": io_bits, "virtual_pins": virtual,
            "qsf": out / f"{name}.qsf", "sdc": out / f"{name}.sdc", "v": out / f"{name}.v"}


def _extract(build_plan, out: pathlib.Path):
    """``BuildPlan.extract`` file by file through atomic_output: no half-written file on failure."""
    for fname, content in build_plan.files.items():
        target = out / fname
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(target) as tmp:
            if isinstance(content, str) and not content.endswith("\n"):
                content += "\n"       # Jinja drops the final newline; Tcl/qsf tools want one
            with open(tmp, "wb" if isinstance(content, bytes) else "w") as f:
                f.write(content)
        # mkstemp makes 0600 files; a plan is meant to be shared and run.
        target.chmod(0o755 if fname.endswith(".sh") else 0o644)


#: The port names Amaranth's Altera platform gives the reset and pixel-clock resources (``<name>_0__io``).
RESET_PORT = "rst_n_0__io"
PIXEL_CLOCK = "clk_pixel_0__io"
#: The camera bus's ports (``SiftTop.camera``: ``valid`` and the pixel payload), as a get_ports pattern.
CAMERA_PORTS = "port_camera__*"

#: The camera bus's timing at the FPGA's pins, from the OV7725 datasheet (OmniVision, version 1.1,
#: 30 March 2007), table 5 "Functional and AC Characteristics", DVP outputs D[9:0]/HREF/VSYNC: they change
#: after PCLK's falling edge (t_PDV <= 5 ns) and are valid at least t_SU = 15 ns before and t_HD = 8 ns
#: after PCLK's rising edge, the edge the pixel domain samples on (its clock is the sensor's PCLK). As
#: input delays against that rising edge: -max = period - t_SU, -min = t_HD.
CAMERA_SETUP_NS = 15.0
CAMERA_HOLD_NS = 8.0


def reset_constraints() -> str:
    """The reset pin's false path: ``rst_n`` is asynchronous (a push-button) and reaches the logic only
    through the per-domain :class:`~amaranth.lib.cdc.ResetSynchronizer` of :class:`hdl.clocking.ClockedTop`
    (``rst_sync_<domain>``: asserted at once, released in step with that domain's clock)."""
    return ("# Reset: asynchronous pin, synchronised per domain (ResetSynchronizer rst_sync_<domain>).\n"
            f"set_false_path -from [get_ports {{{RESET_PORT}}}]")


def camera_constraints(cfg) -> str:
    """``set_input_delay`` of the camera bus against the pixel clock (:data:`CAMERA_SETUP_NS`,
    :data:`CAMERA_HOLD_NS`)."""
    period = 1e9 / cfg.clocks["pixel"]
    hi, lo = period - CAMERA_SETUP_NS, CAMERA_HOLD_NS
    lines = [f"# Camera bus (pixel domain): valid {CAMERA_SETUP_NS:g} ns before and {CAMERA_HOLD_NS:g} ns after "
             "PCLK's rising edge (OV7725 datasheet, table 5: t_SU, t_HD)."]
    if hi < lo:
        lines.append(f"# WARNING: a {period:.3f} ns pixel clock is shorter than the sensor's valid window "
                     f"({CAMERA_SETUP_NS:g} + {CAMERA_HOLD_NS:g} ns): the bus cannot meet it.")
    lines.append(f"set_input_delay -clock {PIXEL_CLOCK} -max {hi:.3f} [get_ports {{{CAMERA_PORTS}}}]")
    lines.append(f"set_input_delay -clock {PIXEL_CLOCK} -min {lo:.3f} [get_ports {{{CAMERA_PORTS}}}]")
    return "\n".join(lines)


def _keepers(pattern: str) -> str:
    return f"[get_keepers {{{pattern}}}]"


#: The crossings of the design cut by a false path, ``(from, to, why)`` keeper patterns: nothing between
#: these nodes needs to meet a setup or hold time. Every other path between two domains is either bounded
#: (:data:`BOUNDED_CROSSINGS`) or, if the RTL ever grows a crossing not listed here, timed by TimeQuest
#: against the unrelated clocks and reported as failing, never silently cut.
CUT_CROSSINGS = (
    ("*|fifo|storage*", "*|fifo|*",
     "dual-clock FIFO storage (AsyncFIFO, written in the write domain) into its read register: a word is "
     "read only after its Gray pointer has crossed"),
    ("*|rst_sync_*|stage1*", "*|fifo|rst_cdc|stage*",
     "a FIFO write domain's reset into its read side's reset synchroniser (asynchronous set)"),
    ("*kp_stats_sync|req", "*kp_stats_sync|req_sync*|stage0*",
     "StatusSnapshot request toggle (one bit) into its two-flip-flop synchroniser"),
    ("*kp_stats_sync|ack", "*kp_stats_sync|ack_sync*|stage0*",
     "StatusSnapshot answer toggle (one bit) into its two-flip-flop synchroniser"),
)

#: The crossings that are bounded, not cut, ``(from, to, kind)`` keeper patterns (:func:`cdc_constraints`):
#: ``gray`` a FIFO pointer into its synchroniser, ``snapshot`` the StatusSnapshot's holding register.
BOUNDED_CROSSINGS = (
    ("*produce_w_gry*", "*produce_cdc|stage0*", "gray"),
    ("*consume_r_gry*", "*consume_cdc|stage0*", "gray"),
    ("*kp_stats_sync|hold*", "*kp_stats_sync|o*", "snapshot"),
)


def cdc_constraints(cfg, *, snapshot: bool = True) -> str:
    """The SDC lines of the design's clock-domain crossings, path by path (``snapshot``: with those of the
    top level's :class:`hdl.cdc.StatusSnapshot`, ``kp_stats_sync``; a block without it would only get
    warnings from Quartus for them).

    There is no ``set_clock_groups -asynchronous``: in Quartus II 13.0 (the last release with Stratix II)
    ``set_max_skew`` "obeys set_false_path and set_clock_groups" (Quartus II Scripting Reference Manual,
    July 2013, ``set_max_skew``), so a blanket clock group, or a clock-to-clock false path, would silently
    drop the skew bounds below. Instead each crossing is named (:data:`CUT_CROSSINGS`,
    :data:`BOUNDED_CROSSINGS`) and no false path covers a bounded one:

    * the Gray-coded pointers of every dual-clock FIFO (``amaranth.lib.fifo.AsyncFIFO`` in
      :class:`hdl.cdc.AsyncStream`: ``produce_w_gry`` -> ``produce_cdc``, ``consume_r_gry`` ->
      ``consume_cdc``): the bits of one pointer change one at a time, but if routing delays differ by more
      than a destination period the synchroniser can capture a code that is neither the old nor the new
      pointer. ``set_max_skew`` bounds that difference and ``set_net_delay`` the delay itself, to 80 % of
      the fastest clock's period (Intel's own DCFIFO constraints use this pair); ``set_max_delay`` (the
      same bound) and ``set_min_delay`` (minus it) replace the setup and hold relationships TimeQuest
      would otherwise derive from the two unrelated clocks' waveforms;
    * the holding register of :class:`hdl.cdc.StatusSnapshot` (``hold`` -> ``o``): it is stable for at least
      two destination (pixel) cycles before the destination samples it, so its bits need only arrive within
      that time (``set_max_delay``, ``set_net_delay``; ``set_min_delay`` minus it);
    * cut (:data:`CUT_CROSSINGS`): the FIFOs' storage into their read registers, the FIFOs' reset
      crossing, and the snapshot's two one-bit handshake toggles into their synchronisers.
    """
    fastest_ns = 1e9 / max(cfg.clocks.values())
    bound = 0.8 * fastest_ns
    snap = 2 * 1e9 / cfg.clocks["pixel"]
    lines = ["# Clock-domain crossings (synth/platform.py: cdc_constraints), path by path. No set_clock_groups:",
             "# Quartus II 13.0's set_max_skew obeys set_false_path and set_clock_groups, so neither covers a",
             "# bounded crossing. Any crossing not named here is timed, and fails, rather than hidden."]
    def keep(frm):
        return snapshot or "kp_stats_sync" not in frm

    for frm, to, kind in filter(lambda c: keep(c[0]), BOUNDED_CROSSINGS):
        f, t, b = _keepers(frm), _keepers(to), bound if kind == "gray" else snap
        if kind == "gray":
            lines.append(f"set_max_skew -from {f} -to {t} {b:.3f}")
        lines.append(f"set_net_delay -from {f} -to {t} -max {b:.3f}")
        lines.append(f"set_max_delay -from {f} -to {t} {b:.3f}")
        lines.append(f"set_min_delay -from {f} -to {t} -{b:.3f}")
    for frm, to, why in filter(lambda c: keep(c[0]), CUT_CROSSINGS):
        lines.append(f"# cut: {why}")
        lines.append(f"set_false_path -from {_keepers(frm)} -to {_keepers(to)}")
    return "\n".join(lines)


def sdc_constraints(cfg, *, camera: bool = True, crossings: bool = True, snapshot: bool = True) -> str:
    """Everything the ``.sdc`` adds to the clocks: :func:`reset_constraints`, with ``camera`` the camera
    bus's :func:`camera_constraints`, with ``crossings`` the :func:`cdc_constraints` (``snapshot`` passed on)."""
    parts = [reset_constraints()]
    if camera:
        parts.append(camera_constraints(cfg))
    if crossings:
        parts.append(cdc_constraints(cfg, snapshot=snapshot))
    return "\n".join(parts)


_CLOCK = re.compile(r"create_clock\s+-name\s+(\S+)\s+-period\s+([0-9.eE+-]+)\s+\[get_ports\s+(\S+)\]")


def read_sdc_clocks(sdc_text: str) -> dict[str, float]:
    """``{clock name: period in ns}`` of the ``create_clock`` lines of an SDC text."""
    return {m.group(1).strip('{}"'): float(m.group(2)) for m in _CLOCK.finditer(sdc_text)}


def _check_plan(files, name, cfg, platform):
    """The plan must name the part, constrain each domain at its period and cut the reset (the flow's
    contract), and must not hide the crossings' bounds behind clock groups."""
    qsf, sdc = files[f"{name}.qsf"], files[f"{name}.sdc"]
    part = platform.part.part
    if f"DEVICE {part}" not in qsf:
        raise RuntimeError(f"{name}.qsf does not name {part}")
    clocks = read_sdc_clocks(sdc)
    for dom in DOMAINS:
        want = 1e9 / cfg.clocks[dom]
        got = [p for n, p in clocks.items() if n.startswith(f"clk_{dom}")]
        if len(got) != 1 or abs(got[0] - want) > 1e-5 * want:
            raise RuntimeError(f"{name}.sdc: clock of domain {dom} is {got}, expected {want:.6f} ns")
    if PIXEL_CLOCK not in clocks:
        raise RuntimeError(f"{name}.sdc: no clock named {PIXEL_CLOCK} (input delays refer to it)")
    if f"set_false_path -from [get_ports {{{RESET_PORT}}}]" not in sdc:
        raise RuntimeError(f"{name}.sdc lacks the false path of the reset pin {RESET_PORT}")
    if re.search(r"^\s*set_clock_groups", sdc, re.M):
        raise RuntimeError(f"{name}.sdc has set_clock_groups: it would override the crossings' set_max_skew")


# ------------------------------------------------------------------------------------------ fit
class NoFit(SynthError):
    """A configuration whose estimate does not fit the device asked for, or any Stratix II."""


#: What a fit is checked on: ``(key of an estimate row, Device attribute, label)``; ``io`` only when the
#: need says how many I/O bits the plan has (:func:`plan` adds them).
FIT_RESOURCES = (("aluts", "aluts", "ALUTs"), ("registers", "registers", "registers"),
                 ("m512", "m512", "M512 blocks"), ("m4k", "m4k", "M4K blocks"), ("mram", "mram", "M-RAM blocks"),
                 ("mult18", "mult18", "18x18 multipliers"), ("io", "user_io", "user I/O pins"))


def _need(need) -> dict:
    """The row an area estimate's fit is judged on: ``need`` itself (a row of :func:`synth.estimate.estimate`
    or a dict with the same keys) or, for a whole estimate, its ``total``."""
    if isinstance(need, dict) and "total" in need and "blocks" in need:
        if need["total"] is None:
            raise SynthError("the estimate has no total (no block could be estimated): nothing to fit")
        need = need["total"]
    if not isinstance(need, dict):
        raise SynthError(f"an area estimate is a dict, got {type(need).__name__}")
    missing = [k for k in ("aluts", "registers", "mult18") if k not in need]
    if missing or ("memory_shapes" not in need and not all(k in need for k in ("m512", "m4k", "mram"))):
        raise SynthError("not an area estimate: it lacks " + ", ".join(missing or ["memory_shapes or m512/m4k/mram"]))
    return need


def device_fit(need, part) -> dict:
    """``need`` (an area estimate, :func:`_need`) on ``part``: ``{"device", "fits", "resources": {key:
    {"used", "available", "fits"}}, "ram_moved"}``.

    RAM blocks are the estimate's memories packed for this device (:func:`synth.estimate.pack_memories`:
    size rule, then rebalanced into the kinds the device has free); an estimate without ``memory_shapes``
    is taken at its own ``m512``/``m4k``/``mram`` counts. I/O is checked when the need has ``io_bits``:
    it fits when the plan may make the ports ``VIRTUAL_PIN``s (``virtual_pins``, the default), otherwise
    only within the package's user I/O."""

    dev = device(part)
    n = _need(need)
    if "memory_shapes" in n:
        ram = pack_memories(n["memory_shapes"], dev)
    else:
        ram = {k: n[k] for k in RAM_KINDS}
        ram.update(preferred=dict(ram), moved={})
    used = {"aluts": n["aluts"], "registers": n["registers"], "mult18": n["mult18"],
            **{k: ram[k] for k in RAM_KINDS}}
    res = {}
    for key, attr, _ in FIT_RESOURCES:
        if key == "io":
            if n.get("io_bits") is None:
                continue
            io, avail = int(n["io_bits"]), dev.user_io
            virtual = io > avail and bool(n.get("virtual_pins", True))
            res[key] = {"used": io, "available": avail, "fits": io <= avail or virtual, "virtual_pins": virtual}
            continue
        res[key] = {"used": used[key], "available": getattr(dev, attr), "fits": used[key] <= getattr(dev, attr)}
    for k in RAM_KINDS:
        res[k]["preferred"] = ram["preferred"][k]
    return {"device": dev.part, "fits": all(r["fits"] for r in res.values()), "resources": res,
            "ram_moved": ram["moved"]}


def fit_table(need) -> list[dict]:
    """:func:`device_fit` of ``need`` on every device of :data:`DEVICES`, smallest first."""
    return [device_fit(need, part) for part in DEVICES]


def smallest_device(need) -> Device:
    """The smallest Stratix II of :data:`DEVICES` that holds ``need``; :class:`NoFit` with the numbers of
    the largest when none does."""
    table = fit_table(need)
    for row in table:
        if row["fits"]:
            return DEVICES[row["device"]]
    raise NoFit(shortfall(table[-1], need))


def _fmt(v) -> str:
    return f"{v:,g}" if isinstance(v, float) and not float(v).is_integer() else f"{int(v):,}"


def shortfall(fit: dict, need=None) -> str:
    """One line: what ``fit`` (a :func:`device_fit`) lacks, e.g. ``needs 429 M4K blocks, EP2S60F672C3 has
    255``, and which device would hold it (when ``need`` is given)."""
    labels = {key: label for key, _, label in FIT_RESOURCES}
    over = [(k, r) for k, r in fit["resources"].items() if not r["fits"]]
    if not over:
        return f"fits {fit['device']}"
    parts = []
    for k, r in over:
        s = f"{_fmt(r['used'])} {labels[k]}"
        if k in ("m512", "m4k", "mram") and r.get("preferred") != r["used"]:
            s += f" ({_fmt(r['preferred'])} before rebalancing into its other RAM blocks)"
        parts.append(s)
    has = ", ".join(f"{_fmt(r['available'])} {labels[k]}" for k, r in over)
    msg = f"needs {', '.join(parts)}; {fit['device']} has {has}"
    if need is not None:
        fits = [row["device"] for row in fit_table(need) if row["fits"]]
        msg += f" (smallest Stratix II that holds it: {fits[0]})" if fits else " (no Stratix II holds it)"
    return msg


def _fit_summary(fit: dict) -> str:
    labels = {key: label for key, _, label in FIT_RESOURCES}
    return f"{fit['device']}: " + ", ".join(f"{labels[k]} {_fmt(r['used'])}/{_fmt(r['available'])}"
                                            for k, r in fit["resources"].items())


def format_fit(table: list[dict]) -> str:
    """A :func:`fit_table` as text: one line per device, ``used/available`` per resource (``!`` where it is
    over), then whether it fits; I/O marked ``v`` where the ports would be virtual pins."""
    if not table:
        return ""
    keys = [k for k, _, _ in FIT_RESOURCES if k in table[0]["resources"]]
    heads = {"aluts": "ALUTs", "registers": "registers", "m512": "M512", "m4k": "M4K", "mram": "M-RAM",
             "mult18": "18x18 mult", "io": "user I/O"}
    cells = []
    for row in table:
        line = []
        for k in keys:
            r = row["resources"][k]
            c = f"{_fmt(r['used'])}/{_fmt(r['available'])}" + ("!" if not r["fits"] else "")
            if k == "io" and r.get("virtual_pins"):
                c += " v"
            line.append(c)
        cells.append(line)
    width = {k: max(len(heads[k]), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)}
    out = [f"{'device':<15} " + " ".join(f"{heads[k]:>{width[k]}}" for k in keys) + "  fits"]
    for row, line in zip(table, cells):
        moved = ", ".join(f"{n} {k}" for k, n in row["ram_moved"].items())
        out.append(f"{row['device']:<15} " + " ".join(f"{c:>{width[k]}}" for k, c in zip(keys, line))
                   + ("   yes" if row["fits"] else "    no") + (f"   (memories moved: {moved})" if moved else ""))
    return "\n".join(out)
