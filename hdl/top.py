"""Top level of the SIFT detector: DoG, OriMag and Kp in three clock domains (Fig. 3).

::

    i (pixel) ─► dog ─┬─ gauss[o] ─► gx_fifo[o] (AsyncFIFO) ─► orimag ─► orimag[o] (orimag domain: FIFOs A/B/C)
                      └─ dog[o] ──► kp_block: fifo[o] (KpFifo 127/256/512, drops when full) ─► arbiter ─► kp
                                                                              ─► features (kp domain: FIFO D)

Domains (submodules only use ``sync`` and are renamed; this module uses them and leaves their
definition to whoever instantiates it): ``pixel`` (camera and DoG,
``cfg.pixel_clock_hz``, 2.304 MHz for 320x240 at 30 fps), ``kp`` (``cfg.kp_hz``, 50 MHz) and ``orimag``
(``cfg.orimag_hz``, 100 MHz). Every crossing is an asynchronous FIFO.

* The camera stream ``i`` may have gaps (blanking). ``i.ready`` drops while the DoG filters flush the end
  of a frame (``DoGBlock.frame_cycles``) or if OriMag falls behind; a real camera's vertical blanking
  covers the flush.
* The DoG->Kp FIFOs never back-pressure the DoG block (the paper's design: the camera cannot wait); when
  one is full its words are dropped, its sticky ``fifo_overflow[o]`` is set and ``fifo_dropped[o]``
  counts them (see :mod:`hdl.kpfifo`).
* ``features`` carries :func:`~hdl.layouts.feature_layout` plus ``frame``: the number (mod 256) of the
  frame the feature belongs to (``KpBlock.frame`` of its octave).
* Status outputs: FIFO monitors (pixel domain), ``frames_in`` (pixel domain: frames whose last pixel
  the DoG accepted) and Kp's cycle-accounting counters (kp domain).
"""

from __future__ import annotations

from amaranth.hdl import Cat, DomainRenamer, Module, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import AsyncFIFO
from amaranth.lib.wiring import In, Out

from golden.config import SiftConfig

from .dog import DoGBlock
from .kp import KpBlock
from .layouts import feature_layout, orimag_layout, pixel_layout, pixel_stream
from .orimag import OriMag

__all__ = ["SiftTop", "top_feature_layout", "PORT_DOMAINS", "KP_STATUS"]

#: Kp's cycle-accounting outputs re-exported by the top level (kp domain).
KP_STATUS = tuple(n for n in KpBlock.KP_STATUS if n not in ("busy", "outcomes"))
FRAME_BITS = KpBlock.FRAME_BITS


def top_feature_layout(cfg) -> data.StructLayout:
    """A feature word of the top level: Kp's feature plus the frame number (mod 256)."""
    return data.StructLayout({"feature": feature_layout(cfg), "frame": unsigned(FRAME_BITS)})


def port_domains(cfg) -> dict:
    """Clock domain of every port of :class:`SiftTop` (for the simulation backends)."""
    d = {"i": "pixel", "features": "kp", "frames_in": "pixel", "busy": "kp"}
    for o in range(cfg.octaves):
        d[f"orimag__{o}"] = "orimag"
        for n in ("fifo_level", "fifo_max", "fifo_max_total", "fifo_overflow", "fifo_dropped", "fifo_frame"):
            d[f"{n}__{o}"] = "pixel"
    for n in KP_STATUS:
        # kp-domain counters, sampled at pixel edges by the harness (read-only status)
        d[n] = "pixel"
    return d


PORT_DOMAINS = port_domains


class SiftTop(wiring.Component):
    """The whole detector (see the module docstring). ``gx_depth``: depth of each pixel->OriMag FIFO."""

    def __init__(self, cfg: SiftConfig, gx_depth: int = 16):
        self.cfg = cfg
        self.gx_depth = gx_depth
        sig = {
            "i": In(pixel_stream(unsigned(8))),
            "orimag": Out(stream.Signature(orimag_layout(cfg))).array(cfg.octaves),
            "features": Out(stream.Signature(top_feature_layout(cfg))),
            "frames_in": Out(16),
            # Simulation status: some DoG word is still queued or in Kp (mixes domains on purpose:
            # only read by test harnesses, never used as logic).
            "busy": Out(1),
        }
        # Per-octave monitors have octave-dependent widths, so they are flat members ``name__o``.
        for o, d in enumerate(cfg.fifo_depths):
            for n in ("fifo_level", "fifo_max", "fifo_max_total"):
                sig[f"{n}__{o}"] = Out(range(d + 1))
            sig[f"fifo_overflow__{o}"] = Out(1)
            sig[f"fifo_dropped__{o}"] = Out(16)
            sig[f"fifo_frame__{o}"] = Out(16)      # `first` words offered to the FIFO (frame number + 1)
        for n in KP_STATUS:
            sig[n] = Out(16 if n.endswith(("min", "max")) else 32)
        super().__init__(sig)

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        # The three domains are used but not defined here: Verilog emission then exposes their clocks
        # and resets as ports (pixel_clk, kp_clk, orimag_clk, ..._rst), the simulators drive them, and
        # the Stratix II platform wrapper (synth/) defines them from its clock pins.

        m.submodules.dog = dog = DomainRenamer("pixel")(DoGBlock(cfg))
        m.submodules.orimag = orimag = DomainRenamer("orimag")(OriMag(cfg))
        # DoG->Kp FIFOs (pixel -> kp, drop when full, never back-pressure), arbiter and Kp
        m.submodules.kp_block = kpb = KpBlock(cfg, pixel_domain="pixel", kp_domain="kp")

        wiring.connect(m, wiring.flipped(self.i), dog.i)
        for o in range(cfg.octaves):
            # pixel -> orimag: the Gaussian image of octave o for OriMag (FIFO width = payload bits).
            glay = pixel_layout(unsigned(8))
            gx = AsyncFIFO(width=glay.size, depth=self.gx_depth, w_domain="pixel", r_domain="orimag")
            m.submodules[f"gx_fifo{o}"] = gx
            m.d.comb += [gx.w_data.eq(dog.gauss[o].payload), gx.w_en.eq(dog.gauss[o].valid),
                         dog.gauss[o].ready.eq(gx.w_rdy),
                         orimag.i[o].payload.eq(gx.r_data), orimag.i[o].valid.eq(gx.r_rdy),
                         gx.r_en.eq(orimag.i[o].ready)]
            wiring.connect(m, orimag.o[o], wiring.flipped(self.orimag[o]))
            wiring.connect(m, dog.dog[o], kpb.i[o])
            m.d.comb += [self._port(f"fifo_level__{o}").eq(kpb.fifo_level[o]),
                         self._port(f"fifo_max__{o}").eq(kpb.fifo_max_level[o]),
                         self._port(f"fifo_max_total__{o}").eq(kpb.fifo_max_level_total[o]),
                         self._port(f"fifo_overflow__{o}").eq(kpb.fifo_overflow[o]),
                         self._port(f"fifo_dropped__{o}").eq(kpb.fifo_dropped[o])]
            with m.If(dog.dog[o].valid & dog.dog[o].ready & dog.dog[o].payload.first):
                m.d.pixel += self._port(f"fifo_frame__{o}").eq(self._port(f"fifo_frame__{o}") + 1)
        for n in KP_STATUS:
            m.d.comb += self._port(n).eq(getattr(kpb, n))
        m.d.comb += self.busy.eq(kpb.busy | Cat(*[kpb.fifo_level[o] != 0 for o in range(cfg.octaves)]).any())

        # Frame tag of each feature (see KpBlock.frame).
        cur = Signal(FRAME_BITS)
        for o in range(cfg.octaves):
            with m.If(kpb.o.payload.octave == o):
                m.d.comb += cur.eq(kpb.frame[o])
        m.d.comb += [self.features.payload.feature.eq(kpb.o.payload), self.features.payload.frame.eq(cur),
                     self.features.valid.eq(kpb.o.valid), kpb.o.ready.eq(self.features.ready)]

        with m.If(self.i.valid & self.i.ready & self.i.payload.last):
            m.d.pixel += self.frames_in.eq(self.frames_in + 1)
        return m

    def _port(self, name):
        return getattr(self, name)
