"""Clock-domain crossings: a dual-clock FIFO behind stream ports, and a status snapshot handshake.

Every stream that crosses between the top level's clock domains (:mod:`hdl.top`: ``pixel``, ``kp``,
``orimag``) goes through an :class:`AsyncStream`, so each crossing is a named ``wiring.connect`` of
streams and no FIFO is wired by hand (Glasgow's ``AsyncQueue`` idea). Storage and pointer
synchronisation are ``amaranth.lib.fifo.AsyncFIFO``'s: Gray-coded pointers through two-flip-flop
synchronisers, block RAM with a synchronous read port. ``AsyncFIFO`` rounds its depth up to a power of
two; :attr:`AsyncStream.depth` is the real depth. A status value read in another domain (Kp's counters
for a processor on the pixel side) crosses through a :class:`StatusSnapshot`, never a plain wire.
"""

from __future__ import annotations

from amaranth.hdl import Module, Shape, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.fifo import AsyncFIFO
from amaranth.lib.wiring import In, Out

__all__ = ["AsyncStream", "StatusSnapshot"]


class AsyncStream(wiring.Component):
    """A stream of ``shape`` payloads from ``w_domain`` to ``r_domain`` through an ``AsyncFIFO``.

    Ports: ``i`` (write domain; ``i.ready`` is the FIFO's ``w_rdy``), ``o`` (read domain), ``w_level``
    (write domain: occupancy as the write side sees it, never below the truth) and ``r_level`` (read
    domain). Latency: a word is readable 3-4 read-clock cycles after it is written; one word per cycle
    on each side."""

    def __init__(self, shape, depth: int, *, w_domain: str, r_domain: str):
        self.shape = shape
        # AsyncFIFO's gray-coded pointers need two entries at least (a 1-deep one does not elaborate);
        # a user that needs exactly one word caps its writes itself (hdl.kp.fifo.KpFifo does).
        self.fifo = AsyncFIFO(width=Shape.cast(shape).width, depth=max(2, depth), w_domain=w_domain,
                              r_domain=r_domain)
        self.depth = self.fifo.depth
        super().__init__({
            "i": In(stream.Signature(shape)),
            "o": Out(stream.Signature(shape)),
            "w_level": Out(range(self.depth + 1)),
            "r_level": Out(range(self.depth + 1)),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.fifo = fifo = self.fifo
        m.d.comb += [
            fifo.w_data.eq(self.i.payload),
            fifo.w_en.eq(self.i.valid),
            self.i.ready.eq(fifo.w_rdy),
            self.w_level.eq(fifo.w_level),
            self.o.payload.eq(fifo.r_data),
            self.o.valid.eq(fifo.r_rdy),
            fifo.r_en.eq(self.o.ready),
            self.r_level.eq(fifo.r_level),
        ]
        return m


class StatusSnapshot(wiring.Component):
    """A multi-bit status value (``shape``) from ``src_domain`` into ``dst_domain``, consistent as a whole.

    A plain multi-bit wire between unrelated clocks can be sampled mid-change (some bits old, some new).
    Here the destination asks for a snapshot by toggling ``req``; the source, seeing the toggle through a
    two-flip-flop synchroniser, copies its value into a holding register and answers by toggling ``ack``;
    the destination, seeing ``ack`` through its own synchroniser, copies the holding register, which has
    then been stable for at least two destination cycles and stays so until the next request, and asks
    again at once. Only the two one-bit toggles cross the domains; the holding register's bits are
    sampled while they cannot change (the multi-cycle-path rule the SDC states for it).

    Ports: ``i`` (source domain), ``o`` (destination domain: the latest complete snapshot, initially
    ``i``'s init value). A snapshot is at most about ``2 + 3`` destination plus ``3`` source cycles old.
    """

    def __init__(self, shape, *, src_domain: str, dst_domain: str, init=None):
        self.shape, self.init = shape, init
        self.src_domain, self.dst_domain = src_domain, dst_domain
        super().__init__({"i": In(shape, init=init), "o": Out(shape, init=init)})

    def elaborate(self, platform):
        m = Module()
        src, dst = m.d[self.src_domain], m.d[self.dst_domain]
        req, ack = Signal(name="req"), Signal(name="ack")
        req_s, ack_s = Signal(name="req_sync"), Signal(name="ack_sync")
        hold = Signal(self.shape, init=self.init, name="hold")
        m.submodules.req_sync = FFSynchronizer(req, req_s, o_domain=self.src_domain)
        m.submodules.ack_sync = FFSynchronizer(ack, ack_s, o_domain=self.dst_domain)
        with m.If(req_s != ack):
            src += [hold.eq(self.i), ack.eq(req_s)]
        with m.If(ack_s == req):
            dst += [self.o.eq(hold), req.eq(~req)]
        return m
