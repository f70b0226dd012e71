"""Top level of the SIFT detector: camera interface, DoG, OriMag and Kp in three clock domains (Fig. 3).

::

  camera (pixel bus, no ready) ─► camera_in ─► dog ─┬─ gauss[o] ─► gx_fifo[o] ─► orimag ─► orimag[o]   (FIFOs A/B/C)
                                                    └─ dog[o] ─► kp_block: fifo[o] ─► arbiter ─► kp ─► features (FIFO D)

Domains (submodules only use ``sync`` and are renamed; this module uses them and leaves their
definition to whoever instantiates it: :class:`hdl.clocking.ClockedTop` (with reset inputs, or
reset-less for the simulators), the Stratix II platform, or the ECP5 build's core top): ``pixel``
(the camera and the DoG block, ``cfg.pixel_clock_hz``: the sensor's pixel clock, 4.80 MHz for the
OV7725's QVGA timing at 30 frames/s), ``kp`` (``cfg.kp_hz``, 75 MHz) and ``orimag``
(``cfg.orimag_hz``, 100 MHz). Every stream crossing is a dual-clock FIFO
(:class:`hdl.cdc.AsyncStream`); Kp's counters reach the pixel domain through a
:class:`hdl.cdc.StatusSnapshot`.

* The camera cannot wait (:mod:`hdl.camera`): nothing here has a ``ready`` towards it. The DoG filters
  flush each frame's last rows during the vertical blanking (``SiftConfig`` checks that it is long
  enough for the first filter); the pixel->OriMag FIFOs are sized from the camera timing and the CORDIC
  capacity (``SiftConfig.orimag_fifo_depths``) so that OriMag never pushes back during active video; the
  DoG->Kp FIFOs never push back at all (they drop, :mod:`hdl.kp.fifo`). A pixel the DoG block cannot
  take anyway is counted by ``camera_status`` (sticky flag, counts) and its frame is cut there.
* ``features`` carries :func:`~hdl.layouts.tagged_feature_layout`: Kp's feature and the number (mod 256)
  of its frame.
* Status outputs: ``camera_status`` and ``fifo[o]`` (pixel domain); ``kp_stats[k]`` (Kp core k's cycle
  accounting, snapshot into the pixel domain); ``busy_pixel`` / ``busy_kp`` / ``busy_orimag`` (each in its
  own domain: the design will still produce output without more input; read by the simulators to
  know when a run is over, never used as logic). The status ports, their layouts, domains and decoders
  are the table :data:`hdl.status.STATUS`, from which their members here and :func:`port_domains` derive.
* Parallelism from the configuration: ``cfg.cordic_units`` CORDIC modules per group
  (:mod:`hdl.orimag.block`) and ``cfg.kp_cores`` Kp cores (:mod:`hdl.kp.block`); at 1 each, the paper's
  design.
"""

from __future__ import annotations

from amaranth.hdl import Cat, DomainRenamer, Module
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from golden.config import SiftConfig
from golden.descriptor_params import DEFAULT_PARAMS

from .camera import CameraInput
from .cdc import AsyncStream, StatusSnapshot
from .descriptor import DescriptorEngine, check_params
from .dog import DoGBlock
from .kp import KpBlock
from .layouts import (
    camera_signature,
    descriptor_layout,
    frame_count_bits,
    orimag_layout,
    pixel_layout,
    tagged_feature_layout,
)
from .orimag import OriMag
from .status import STATUS, status_port

__all__ = ["SiftTop", "port_domains", "DOMAINS", "STREAM_DOMAINS"]

#: The top level's clock domains (the module docstring).
DOMAINS = ("pixel", "kp", "orimag")


#: Clock domain of each stream port of :class:`SiftTop` (``orimag`` an array: ``orimag__<o>``).
STREAM_DOMAINS = {"camera": "pixel", "features": "kp", "descriptors": "orimag", "orimag": "orimag"}


def port_domains(cfg) -> dict:
    """Clock domain of every port of :class:`SiftTop` (for the simulation backends): the streams
    (:data:`STREAM_DOMAINS`), the status ports (:data:`hdl.status.STATUS`) and ``busy_<domain>``."""
    d = {k: v for k, v in STREAM_DOMAINS.items() if k != "orimag"}
    d |= {p.name: p.domain for p in STATUS}
    d |= {f"busy_{dom}": dom for dom in DOMAINS}
    d |= {f"orimag__{o}": STREAM_DOMAINS["orimag"] for o in range(cfg.octaves)}
    return d


class SiftTop(wiring.Component):
    """The whole detector (see the module docstring); ``descriptors=True`` adds the on-chip descriptor
    engine (:class:`hdl.descriptor.DescriptorEngine`, ``params`` its
    :class:`~golden.descriptor_params.DescriptorParams`)."""

    def __init__(self, cfg: SiftConfig, *, descriptors: bool = False, params=None):
        self.cfg = cfg
        self.with_descriptors = descriptors
        if descriptors:
            self.params = DEFAULT_PARAMS if params is None else params
            check_params(cfg, self.params)
        self.gx_depths = cfg.orimag_fifo_depths
        self.cores = len(cfg.kp_groups)
        #: What the emitted Verilog depends on besides the hdl/ sources (a cache key for the simulators).
        self.cache_token = repr(sorted(cfg.summary().items()))
        if descriptors:
            self.cache_token += repr(self.params)
        members = {
            "camera": In(camera_signature()),
            "orimag": Out(stream.Signature(orimag_layout(cfg))).array(cfg.octaves),
            "features": Out(stream.Signature(tagged_feature_layout(cfg))),
            **self._status_members(descriptors=False),
            "busy_pixel": Out(1),
            "busy_kp": Out(1),
            "busy_orimag": Out(1),
        }
        if descriptors:
            members["descriptors"] = Out(stream.Signature(descriptor_layout(cfg)))
            members |= self._status_members(descriptors=True)
        super().__init__(members)

    def _status_members(self, descriptors: bool) -> dict:
        """The status ports (:data:`hdl.status.STATUS`) that exist without the descriptor engine, or with
        ``descriptors`` the ones only it adds."""
        return {p.name: Out(p.shape(self.cfg), init=p.init_value(self.cfg))
                for p in STATUS if p.descriptors == descriptors}

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        m.submodules.camera_in = cam = DomainRenamer("pixel")(CameraInput(frame_count_bits(cfg)))
        m.submodules.dog = dog = DomainRenamer("pixel")(DoGBlock(cfg))
        m.submodules.orimag = orimag = DomainRenamer("orimag")(OriMag(cfg))
        # DoG->Kp FIFOs (pixel -> kp, drop when full, never back-pressure), arbiter(s) and Kp core(s)
        m.submodules.kp_block = kpb = KpBlock(cfg, pixel_domain="pixel", kp_domain="kp")
        stats_shape = self.signature.members["kp_stats"].shape
        m.submodules.kp_stats_sync = snap = StatusSnapshot(stats_shape, src_domain="kp", dst_domain="pixel",
                                                           init=status_port("kp_stats").init_value(cfg))

        wiring.connect(m, wiring.flipped(self.camera), cam.i)
        wiring.connect(m, cam.o, dog.i)
        busy_pixel = [cam.o.valid, dog.busy]
        busy_orimag = [orimag.busy]
        busy_kp_extra = []
        for o in range(cfg.octaves):
            # pixel -> orimag: the Gaussian image of octave o for OriMag.
            m.submodules[f"gx_fifo{o}"] = gx = AsyncStream(pixel_layout(), self.gx_depths[o],
                                                           w_domain="pixel", r_domain="orimag")
            wiring.connect(m, dog.gauss[o], gx.i)
            wiring.connect(m, gx.o, orimag.i[o])
            wiring.connect(m, orimag.o[o], wiring.flipped(self.orimag[o]))
            wiring.connect(m, dog.dog[o], kpb.i[o])
            busy_pixel += [gx.w_level != 0, kpb.fifo[o].level != 0]
            busy_orimag += [gx.r_level != 0, self.orimag[o].valid]
        if self.with_descriptors:
            # The engine (orimag domain) taps OriMag's outputs (it is always ready) and takes every feature
            # through a kp -> orimag FIFO; ``features`` is a copy of what enters that FIFO: a feature moves
            # when both take it (the engine's FIFO is drained every cycle; a reader of ``features`` that
            # stalls holds Kp, as without the engine).
            m.submodules.descriptor = eng = DomainRenamer("orimag")(DescriptorEngine(cfg, self.params))
            m.submodules.feature_cdc = fc = AsyncStream(tagged_feature_layout(cfg), 16, w_domain="kp",
                                                        r_domain="orimag")
            wiring.connect(m, fc.o, eng.features)
            m.d.comb += [fc.i.p.eq(kpb.o.p), self.features.p.eq(kpb.o.p),
                         fc.i.valid.eq(kpb.o.valid & self.features.ready),
                         self.features.valid.eq(kpb.o.valid & fc.i.ready),
                         kpb.o.ready.eq(fc.i.ready & self.features.ready)]
            for o in range(cfg.octaves):
                m.d.comb += [eng.orimag[o].valid.eq(self.orimag[o].valid & self.orimag[o].ready),
                             eng.orimag[o].p.eq(self.orimag[o].p)]
            wiring.connect(m, eng.o, wiring.flipped(self.descriptors))
            m.d.comb += self.desc_status.eq(eng.status)
            busy_orimag += [eng.busy, fc.r_level != 0]
            busy_kp_extra.append(fc.w_level != 0)
        else:
            wiring.connect(m, kpb.o, wiring.flipped(self.features))
        m.d.comb += [
            self.camera_status.eq(cam.monitor),
            self.fifo.eq(kpb.fifo),
            snap.i.eq(kpb.stats),
            self.kp_stats.eq(snap.o),
            self.busy_pixel.eq(Cat(*busy_pixel).any()),
            self.busy_kp.eq(Cat(kpb.busy, self.features.valid, *busy_kp_extra).any()),
            self.busy_orimag.eq(Cat(*busy_orimag).any()),
        ]
        return m
