"""Lowest-octave-first arbiter between the DoG->Kp FIFOs and the shared Kp block (IV-C3, Fig. 3).

The paper: "the implemented hardware gives priority to the lowest channel whenever more than one FIFO
has data waiting to be processed". :class:`LowestFirstArbiter` has ``n`` input streams and one output
stream whose payload is ``{"index": input number (= octave), "payload": the input's payload}``.

Each time the output register is free (empty, or being emptied in this cycle) it takes one word from the
lowest-numbered input whose ``valid`` is high: that input alone sees ``ready`` high. The choice is made
afresh per word, so there is no lock-in and no fairness: a higher input is served exactly when every lower
input is empty in that cycle (no starvation as long as the lower octaves leave gaps, which they must since
the Kp consumes faster than the DoG produces on average). Back-pressure: the output register holds its
word while ``o.ready`` is low and no input is taken.

Latency 1 cycle (registered output); throughput 1 word per cycle. Single domain ``sync`` (the top level
renames it to ``kp``).
"""

from __future__ import annotations

from amaranth.hdl import Module, Signal, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["LowestFirstArbiter", "arbiter_layout"]


def arbiter_layout(n: int, payload_layout) -> data.StructLayout:
    """Output payload of a ``n``-input arbiter: the input number and that input's payload."""
    return data.StructLayout({"index": unsigned(max(1, (n - 1).bit_length())), "payload": payload_layout})


class LowestFirstArbiter(wiring.Component):
    """``n`` streams of ``payload_layout`` in (``i[k]``), one stream of :func:`arbiter_layout` out (``o``)."""

    def __init__(self, n: int, payload_layout):
        if n < 1:
            raise ValueError(f"arbiter needs at least one input, got {n}")
        self.n = n
        super().__init__({
            "i": In(stream.Signature(payload_layout)).array(n),
            "o": Out(stream.Signature(arbiter_layout(n, payload_layout))),
        })

    def elaborate(self, platform):
        m = Module()
        free = Signal()
        m.d.comb += free.eq(~self.o.valid | self.o.ready)
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        # Priority chain: the first valid input in index order wins; If/Elif gives exactly that.
        with m.If(free):
            for k in range(self.n):
                cond = self.i[k].valid
                with (m.If(cond) if k == 0 else m.Elif(cond)):
                    m.d.comb += self.i[k].ready.eq(1)
                    m.d.sync += [
                        self.o.valid.eq(1),
                        self.o.payload.index.eq(k),
                        self.o.payload.payload.eq(self.i[k].payload),
                    ]
        return m
