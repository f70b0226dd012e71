"""The descriptor engine's angle tables: the region step ROM and the quarter-wave sin / cos ROM.

Both read :func:`golden.descriptor_int.tables` and give their value ``latency`` cycles after the
address is presented: the step ROM's output goes straight to registers (one cycle, the block RAM's
read); the sin / cos ROM's is registered after its sign (two cycles), so that the memory's output and
the negation never feed the multipliers of the rotated grid in the same cycle.
"""

from __future__ import annotations

import numpy as np
from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out

from golden import descriptor_int as gd

__all__ = ["StepRom", "TrigRom", "check_quarter_wave"]


class StepRom(wiring.Component):
    """The region's step ``s`` (Q.STEP_FRAC octave pixels per grid unit) of scale index ``index``
    (signed: clamped to the table), ``latency`` cycles after ``index``."""

    latency = 1

    def __init__(self, t):
        self.t = t
        self.table = [int(v) for v in t.step]
        super().__init__({
            "index": In(signed(16)),
            "s": Out(unsigned(max(self.table).bit_length())),
        })

    def elaborate(self, platform):
        m = Module()
        n = len(self.table)
        m.submodules.rom = rom = memory.Memory(shape=self.s.shape(), depth=n, init=self.table)
        rd = rom.read_port(transparent_for=())
        i = self.index
        m.d.comb += rd.addr.eq(Mux(i < 0, 0, Mux(i > n - 1, n - 1, i)))
        m.d.comb += self.s.eq(rd.data)
        return m


class TrigRom(wiring.Component):
    """``cos`` and ``sin`` (signed Q.TRIG_FRAC) of the 16-bit binary angle ``theta``, ``latency``
    cycles after it (2: the signed values registered; 1: straight from the ROM): one quarter-wave ROM
    of cosines (1025 entries of 15 bits at the default), read twice, and the signs by quadrant (the
    reconstruction equals golden's full tables exactly: :func:`check_quarter_wave`)."""

    def __init__(self, t, *, latency: int = 2):
        if latency not in (1, 2):
            raise ValueError(f"latency must be 1 or 2, got {latency!r}")
        self.t, self.latency = t, latency
        self.nq = 1 << (gd.TRIG_INDEX_BITS - 2)
        self.quarter = [int(v) for v in t.cos[:self.nq + 1]]
        check_quarter_wave(t, self.quarter)
        super().__init__({
            "theta": In(16),
            "cos": Out(signed(gd.TRIG_FRAC + 2)),
            "sin": Out(signed(gd.TRIG_FRAC + 2)),
        })

    def elaborate(self, platform):
        m = Module()
        nq = self.nq
        m.submodules.rom = rom = memory.Memory(shape=unsigned(gd.TRIG_FRAC + 1), depth=nq + 1, init=self.quarter)
        cos_rd = rom.read_port(transparent_for=())
        sin_rd = rom.read_port(transparent_for=())
        ti = Signal(gd.TRIG_INDEX_BITS)
        tsh = gd.ANGLE_BITS - gd.TRIG_INDEX_BITS
        m.d.comb += ti.eq((self.theta + (1 << (tsh - 1))) >> tsh)
        quad, rq = ti[-2:], ti[:-2]
        m.d.comb += [cos_rd.addr.eq(Mux(quad[0], nq - rq, rq)), sin_rd.addr.eq(Mux(quad[0], rq, nq - rq))]
        quad_r = Signal(2)                  # the quadrant of the read in flight (data next cycle)
        m.d.sync += quad_r.eq(quad)
        # quadrant 0: (Q[r], Q[q-r]); 1: (-Q[q-r], Q[r]); 2: (-Q[r], -Q[q-r]); 3: (Q[q-r], -Q[r])
        dom = m.d.sync if self.latency == 2 else m.d.comb
        dom += [self.cos.eq(Mux(quad_r[0] ^ quad_r[1], -cos_rd.data, cos_rd.data)),
                self.sin.eq(Mux(quad_r[1], -sin_rd.data, sin_rd.data))]
        return m


def check_quarter_wave(t, quarter):
    """ValueError unless golden's sin / cos tables are the quarter wave ``quarter`` by symmetry."""
    n = len(t.cos)
    q = n // 4
    i = np.arange(n)
    quad, r = i // q, i % q
    Q = np.asarray(quarter)
    cos = np.where(quad == 0, Q[r], np.where(quad == 1, -Q[q - r], np.where(quad == 2, -Q[r], Q[q - r])))
    sin = np.where(quad == 0, Q[q - r], np.where(quad == 1, Q[r], np.where(quad == 2, -Q[q - r], -Q[r])))
    if not (np.array_equal(cos, t.cos) and np.array_equal(sin, t.sin)):
        raise ValueError("the sin / cos tables are not quarter-wave symmetric")
