"""The descriptor engine's sums: the 36-bin orientation histogram and the 128 descriptor accumulators.

:class:`DescriptorAccumulator` takes one sample's two orientation contributions per cycle (``c0`` to
bin ``o0``, ``c1`` to ``o0 + 1``) at grid point ``(u, v)`` and adds each, times its two spatial
weights, to the 2 x 2 sub-regions around the point: eight targets a sample. Its 128 registers are 8
banks of 16, banked by the parity of the sub-region row, column and orientation bin, so that the eight
targets of one sample fall in eight different banks: eight additions per cycle, no conflicts::

    6a  per bank: its sub-region and bin among the 2 x 2 x 2 targets, registered
    6b  c * wx * wy (shift-and-add: the weights are odd eighths)
    7   acc[bank][entry] += product

Every register has its own adder, enabled when the bank's entry names it: no read multiplexer
before the adders. The sums are read out as a shift register in golden's order, index ``(i ns + j) nb
+ o``: ``value`` is the first, ``shift`` moves the next one up (and a zero in at the end), so that the
readout needs no 128-way multiplexer either. :class:`OrientationHistogram` is built the same way.
"""

from __future__ import annotations

from amaranth.hdl import Array, Const, Module, Mux, Signal
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from golden import descriptor_int as gd

__all__ = ["ACC_BITS", "HIST_BITS_ORI", "DescriptorAccumulator", "OrientationHistogram", "contribution_layout"]

ACC_BITS = 32           # one descriptor sum
HIST_BITS_ORI = 22      # one orientation bin: 256 samples of at most 14 bits
W_BITS = HIST_BITS_ORI - 8      # a sample's weighted magnitude (Q.W_FRAC)
C_BITS = W_BITS + gd.ORI_FRAC + 1


def contribution_layout(params) -> data.StructLayout:
    """One descriptor sample: ``c0``, ``c1`` (its weight split between bins ``o0`` and ``o0 + 1``, Q.(W_FRAC +
    ORI_FRAC)), ``o0``, and its grid point ``u`` (column), ``v`` (row)."""
    R = params.region
    return data.StructLayout({"valid": 1, "c0": C_BITS, "c1": C_BITS, "o0": range(params.desc_bins),
                              "u": range(R), "v": range(R)})


class OrientationHistogram(wiring.Component):
    """The orientation pass's 36 bins: ``clear``; ``add``: ``hist[code] += w``; ``value``: the first bin,
    ``shift`` moves the next one up (module docstring)."""

    def __init__(self, cfg):
        self.bins = cfg.ori_bins
        super().__init__({
            "clear": In(1),
            "add": In(1),
            "code": In(range(cfg.ori_bins)),
            "w": In(W_BITS),
            "shift": In(1),
            "value": Out(HIST_BITS_ORI),
        })

    def elaborate(self, platform):
        m = Module()
        hist = [Signal(HIST_BITS_ORI, name=f"hist{k}") for k in range(self.bins)]
        _sums(m, hist, self.clear, self.shift, [(self.add & (self.code == k), self.w) for k in range(self.bins)])
        m.d.comb += self.value.eq(hist[0])
        return m


class DescriptorAccumulator(wiring.Component):
    """See the module docstring. ``t``: :func:`golden.descriptor_int.tables`. ``busy``: a sample is in
    stages 6a, 6b (its sums not yet complete)."""

    def __init__(self, params, t):
        self.params, self.t = params, t
        self.ns, self.nb, self.cell = t.ns, t.nb, t.cell
        self.n = t.ns * t.ns * t.nb
        hs = (t.ns + 1) // 2
        self.per_bank = hs * hs * (t.nb // 2)
        super().__init__({
            "i": In(contribution_layout(params)),
            "clear": In(1),
            "shift": In(1),
            "value": Out(ACC_BITS),
            "busy": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        ns, nb, per_bank = self.ns, self.nb, self.per_bank
        hs = (ns + 1) // 2
        banks = [[Signal(ACC_BITS, name=f"acc{b}_{e}") for e in range(per_bank)] for b in range(8)]
        prods, entries, ens = self._products(m)
        adds = {}                           # stage 7
        for b in range(8):
            for e, r in enumerate(banks[b]):
                adds[id(r)] = (ens[b] & (entries[b] == e), prods[b])
        v6a, v6 = Signal(), Signal()         # a sample in stage 6a, 6b (whether or not it has targets)
        m.d.sync += [v6a.eq(self.i.valid), v6.eq(v6a)]
        m.d.comb += self.busy.eq(v6a | v6)
        flat = []                           # golden order: index ((i ns + j) nb + o)
        for i in range(ns):
            for j in range(ns):
                for oo in range(nb):
                    b = ((i & 1) << 2) | ((j & 1) << 1) | (oo & 1)
                    flat.append(banks[b][((i >> 1) * hs + (j >> 1)) * (nb // 2) + (oo >> 1)])
        _sums(m, flat, self.clear, self.shift, [adds[id(r)] for r in flat])
        m.d.comb += self.value.eq(flat[0])
        return m

    def _products(self, m):
        """Stages 6a and 6b: per bank, its product, entry and enable."""
        ns, nb, cell, per_bank = self.ns, self.nb, self.cell, self.per_bank
        hs = (ns + 1) // 2
        t, i = self.t, self.i
        blk_tab = Array(Const(int(v), range(ns + 1)) for v in t.blk)
        xw_tab = Array(Const(int(v), range(2 * cell + 1)) for v in t.xw)
        # (each table read once into a signal: an ArrayProxy is re-emitted at every use)
        bi, bj = Signal(range(ns + 1)), Signal(range(ns + 1))
        yw, xw = Signal(range(2 * cell + 1)), Signal(range(2 * cell + 1))
        m.d.comb += [bi.eq(blk_tab[i.v]), bj.eq(blk_tab[i.u]), yw.eq(xw_tab[i.v]), xw.eq(xw_tab[i.u])]
        o1 = Signal(range(nb))
        m.d.comb += o1.eq(i.o0 + 1)           # mod nb (power of two)
        prods, entries, ens = [], [], []
        for b in range(8):
            pi, pj, po = b >> 2, (b >> 1) & 1, b & 1
            i_sel = bi[0] == pi
            i_idx = Mux(i_sel, bi, bi - 1)
            i_w = Mux(i_sel, yw, 2 * cell - yw)
            i_ok = Mux(i_sel, bi < ns, bi >= 1)
            j_sel = bj[0] == pj
            j_idx = Mux(j_sel, bj, bj - 1)
            j_w = Mux(j_sel, xw, 2 * cell - xw)
            j_ok = Mux(j_sel, bj < ns, bj >= 1)
            o_sel = i.o0[0] == po
            o_idx = Mux(o_sel, i.o0, o1)
            c_a = Signal(C_BITS, name=f"c6a_{b}")
            iw_a, jw_a = Signal(range(2 * cell + 1), name=f"iw6a_{b}"), Signal(range(2 * cell + 1), name=f"jw6a_{b}")
            en_a = Signal(name=f"en6a_{b}")
            ent_a = Signal(range(per_bank), name=f"ent6a_{b}")
            m.d.sync += [c_a.eq(Mux(o_sel, i.c0, i.c1)), iw_a.eq(i_w), jw_a.eq(j_w), en_a.eq(i.valid & i_ok & j_ok),
                         ent_a.eq(((i_idx >> 1) * hs + (j_idx >> 1)) * (nb // 2) + (o_idx >> 1))]
            pr = Signal(ACC_BITS, name=f"prod{b}")
            en = Signal(name=f"en{b}")
            ent = Signal(range(per_bank), name=f"ent{b}")
            m.d.sync += [pr.eq(_times_odd(_times_odd(c_a, iw_a), jw_a) if cell == 4 else c_a * iw_a * jw_a),
                         en.eq(en_a), ent.eq(ent_a)]
            prods.append(pr)
            entries.append(ent)
            ens.append(en)
        return prods, entries, ens


def _sums(m, regs, clear, shift, adds):
    """``regs`` as accumulators: ``clear`` zeroes them; ``shift`` moves each up one (``regs[k] <=
    regs[k + 1]``, a zero into the last); else ``regs[k] += value`` where ``adds[k] = (en, value)``."""
    for k, (r, (en, value)) in enumerate(zip(regs, adds)):
        with m.If(clear):
            m.d.sync += r.eq(0)
        with m.Elif(shift):
            m.d.sync += r.eq(regs[k + 1] if k + 1 < len(regs) else 0)
        with m.Elif(en):
            m.d.sync += r.eq(r + value)


def _times_odd(x, w):
    """``x * w`` for a small odd ``w`` (1, 3, 5, 7: the spatial weights in eighths) by shift-and-add and a
    4-way choice, so that these eight products per cycle take no hardware multiplier."""
    return Array([x, x + (x << 1), x + (x << 2), (x << 3) - x])[w >> 1]
