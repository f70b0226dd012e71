"""The cycle accounting of the Kp block: per DoG word class the words and the Kp cycles they took, the
min/max cycles of one candidate word and of one stability check, and the count of every golden outcome
(:func:`~hdl.layouts.kp_stats_layout`, the report beside the paper's 4 / 9 / 44-132 cycles).

:class:`KpCounters` counts events that Kp's state machine signals; every count but the border
words' is updated one cycle after its event, from registered copies, so that the statistics never
lengthen the state machine's paths. Checked against a Python model of the same event sequence in
``tests/test_hdl_kp_parts.py``.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from golden.kp import REASONS

from ..layouts import KP_STATS_INIT, kp_stats_layout

__all__ = ["KpCounters", "NO_OUTCOME"]

#: ``outcome`` when no stability check ends.
NO_OUTCOME = len(REASONS)


def sat16(v):
    """``v + 1``, saturating at 0xFFFF (16-bit cycle counts)."""
    return Mux(v == 0xFFFF, v, v + 1)


class KpCounters(wiring.Component):
    """Kp's statistics (``stats``) from one-cycle event strobes.

    A word's cycles run from its accepting cycle (``word``: a DoG word is taken) up to the cycle before
    Kp is ready again, the cycle in which it ends: ``quick`` (rejected from its own-pixel scale test),
    ``noncand`` (no candidate scale in its window), ``cand_done`` (the last candidate scale of a word for
    which ``cand`` was signalled is done). A ``border`` word (signalled with ``word``) counts one cycle at
    once. A stability check runs from ``check`` (its first cycle; repeated, the last one counts) to the
    cycle in which ``outcome`` (default :data:`NO_OUTCOME`) names its end (a ``REASONS`` index). The
    cycle counts of one word and of one check saturate at 65,535.
    """

    def __init__(self):
        super().__init__({
            "word": In(1), "border": In(1), "quick": In(1), "noncand": In(1), "cand": In(1),
            "cand_done": In(1), "check": In(1), "outcome": In(range(NO_OUTCOME + 1), init=NO_OUTCOME),
            "stats": Out(kp_stats_layout(), init=KP_STATS_INIT),
        })

    def elaborate(self, platform):
        m = Module()
        st = self.stats
        wcyc = Signal(16)
        ccyc = Signal(16)
        cand = Signal()          # the current word has candidate scales
        m.d.sync += [wcyc.eq(Mux(self.word, 1, sat16(wcyc))), ccyc.eq(Mux(self.check, 1, sat16(ccyc)))]
        with m.If(self.word):
            m.d.sync += cand.eq(0)
        with m.Elif(self.cand):
            m.d.sync += cand.eq(1)
        with m.If(self.border):
            m.d.sync += [st.words_border.eq(st.words_border + 1), st.cycles_border.eq(st.cycles_border + 1)]

        # A cycle late, from registers (the extremum test's 26 comparisons feed ``noncand`` / ``cand``).
        w_done, w_cand, w_tot = Signal(), Signal(), Signal(16)
        c_done, c_tot = Signal(), Signal(16)
        outcome_d = Signal.like(self.outcome)
        noncand_d, cand_d, quick_d = Signal(), Signal(), Signal()
        m.d.sync += [w_done.eq(self.quick | self.noncand | self.cand_done), w_cand.eq(cand),
                     w_tot.eq(sat16(wcyc)), c_done.eq(self.outcome != NO_OUTCOME), c_tot.eq(sat16(ccyc)),
                     outcome_d.eq(self.outcome),
                     noncand_d.eq(self.noncand), cand_d.eq(self.cand), quick_d.eq(self.quick)]
        with m.If(w_done):
            with m.If(w_cand):
                m.d.sync += st.cycles_cand.eq(st.cycles_cand + w_tot)
                with m.If(w_tot < st.cand_cycles_min):
                    m.d.sync += st.cand_cycles_min.eq(w_tot)
                with m.If(w_tot > st.cand_cycles_max):
                    m.d.sync += st.cand_cycles_max.eq(w_tot)
            with m.Else():
                m.d.sync += st.cycles_noncand.eq(st.cycles_noncand + w_tot)
        with m.If(c_done):
            with m.If(c_tot < st.check_cycles_min):
                m.d.sync += st.check_cycles_min.eq(c_tot)
            with m.If(c_tot > st.check_cycles_max):
                m.d.sync += st.check_cycles_max.eq(c_tot)
        with m.If(noncand_d | quick_d):       # (never both: a word ends once)
            m.d.sync += st.words_noncand.eq(st.words_noncand + 1)
        with m.If(quick_d):
            m.d.sync += st.words_quick.eq(st.words_quick + 1)
        with m.If(cand_d):
            m.d.sync += st.words_cand.eq(st.words_cand + 1)
        with m.Switch(outcome_d):
            for k in range(len(REASONS)):
                with m.Case(k):
                    m.d.sync += st.outcomes[k].eq(st.outcomes[k] + 1)
        return m
