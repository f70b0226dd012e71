"""The extremum test of the Kp block (III-A, IV-C3, Fig. 8): the 26-neighbour comparison of every middle
scale at once (:class:`Extreme`, the paper's Extreme module) and the own-pixel scale test stored with
each DoG word (:func:`own_pixel_test`), both bit-exact with :mod:`golden.kp`.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..layouts import dog_shape

__all__ = ["Extreme", "own_pixel_test", "all_of"]


def all_of(terms):
    """AND of a list of 1-bit values."""
    return Cat(*terms).all()


def own_pixel_test(m, word, cfg) -> Signal:
    """The part of the 26-neighbour test that compares D_s with D_(s-1) and D_(s+1) of the *same* pixel
    (golden ``_own_pixel_scale_test``): one bit per middle scale, combinational from one DoG word.

    A centre failing it at every middle scale cannot be a candidate: Kp stores the bits with the word
    and rejects such a centre from one read (its PRE state)."""
    n = cfg.dog_count
    out = Signal(n - 2, name="pre_in")
    for s in range(1, n - 1):
        c, lo, hi = word.data[s], word.data[s - 1], word.data[s + 1]
        mag = Mux(c < 0, -c, c) if cfg.dog_signed else c
        ge = (c >= lo) if cfg.extremum_tiebreak else (c > lo)
        le = (c <= lo) if cfg.extremum_tiebreak else (c < lo)
        mx = ge & (c > hi)
        mn = le & (c < hi)
        m.d.comb += out[s - 1].eq((mag >= cfg.extremum_threshold_lsb) & ((mx | mn) if cfg.dog_signed else mx))
    return out



class Extreme(wiring.Component):
    """The paper's Extreme module (IV-C3, Fig. 8): the 26-neighbour test of every middle scale at once.

    ``window[3*dy + dx]``: the ``dog_count`` DoG values of pixel (x+dx-1, y+dy-1); ``mask[s]`` is 1 when
    scale ``s`` (1..dog_count-2) of the centre is greater than all 26 neighbours (or, with signed DoG,
    smaller than all of them; ties with earlier neighbours allowed when ``cfg.extremum_tiebreak``, as
    golden) and ``|D| >= cfg.extremum_threshold_lsb``. Combinational: 26 comparisons per middle scale and
    direction (greater / smaller), all in parallel.
    """

    def __init__(self, cfg):
        self.cfg = cfg
        word = data.ArrayLayout(dog_shape(cfg), cfg.dog_count)
        super().__init__({"window": In(data.ArrayLayout(word, 9)), "mask": Out(cfg.dog_count)})

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        n = cfg.dog_count
        for s in range(1, n - 1):
            ctr = self.window[4][s]
            gt, lt = [], []
            for ds in (-1, 0, 1):
                for k in range(9):
                    if ds == 0 and k == 4:
                        continue
                    v = self.window[k][s + ds]
                    # golden.kp: ties allowed with the neighbours before the centre in (s, y, x) order
                    before = cfg.extremum_tiebreak and (ds < 0 or (ds == 0 and k < 4))
                    gt.append(ctr >= v if before else ctr > v)
                    lt.append(ctr <= v if before else ctr < v)
            all_gt = Signal(name=f"gt{s}")
            all_lt = Signal(name=f"lt{s}")
            m.d.comb += [all_gt.eq(all_of(gt)), all_lt.eq(all_of(lt))]
            mag = Mux(ctr < 0, -ctr, ctr) if cfg.dog_signed else ctr
            strong = mag >= cfg.extremum_threshold_lsb
            m.d.comb += self.mask[s].eq(((all_gt | all_lt) if cfg.dog_signed else all_gt) & strong)
        return m

