"""Kp block: extremum detection, location refinement, contrast and edge checks (III-A, III-B, IV-C3, Fig. 8).

Bit-exact implementation of :func:`golden.kp.detect` (read its docstring: the integer derivatives, the
adjugate, the single truncating Q.8 division, the move/reject rules, ``>> 3`` floor contrast, the integer
edge test). One Kp is shared by all octaves (the paper's Fig. 3): its input ``i`` is the output of the
:class:`~hdl.kp.arbiter.LowestFirstArbiter` (``index`` = octave, ``payload`` = one
:func:`~hdl.layouts.dog_layout` word: the ``dog_count`` DoG values of that octave at one (x, y)); its output
``o`` is the feature stream (the paper's FIFO D, :func:`~hdl.layouts.feature_layout`).

Row storage (:class:`~hdl.kp.rowstore.RowStore`). Per octave a circular row buffer of ``R = 2*window_rows
+ 4`` rows of ``width_o`` words (all ``dog_count`` scales of one pixel per word). Golden lets a point move
at most ``window_rows`` rows from its candidate row and needs the 3x3x3 block around it, so the rows
``cy - (window_rows+1) .. cy + (window_rows+1)`` must be complete: the centre processed when word (x, y)
arrives is ``(x, y - L)`` with lag ``L = window_rows + 2`` (rows up to y-1 are complete; row y is being
written into the slot of row y-R, which is not needed). Columns need no lag because the rows read are
complete. Rows ``H-L .. H-1`` are never processed as centres, so Kp requires ``kp_border >= L`` (they are
border rows then; the configuration refuses a smaller border). Memory bits: ``R * sum(width_o) *
(dog_count * dog_bits + dog_count - 2)``, the DoG words and their own-pixel test bits (161,280 for the
default 320x240 with signed 9-bit DoG; 94,080 with the paper preset's 5-bit DoG).

Position tracking (in the row store). Per octave, x/y counters and the row slot; a word with ``first``
restarts the octave at (0, 0), ``eol`` ends a line; words before the first ``first`` after reset are
ignored (counted as border), so Kp resynchronises on every frame start. A frame truncated by a FIFO
overflow (the FIFO then drops the rest of the frame, see :mod:`hdl.kp.fifo`) is a prefix of the true
frame: every feature Kp emits for it is a golden feature of that frame; the next frame starts clean.

State machine (one DoG word at a time; cycles in brackets)::

    IDLE   [1]  accept the word, write it (and its own-pixel scale test, 3 bits) to its row buffer,
                classify: border -> IDLE; the row store reads ahead the stored scale test of the centre
                of the octave's next word (it is in a register when that word comes)
    PRE    [1]  no middle scale of the centre beats its own pixel's D(s-1), D(s+1) -> IDLE (non-candidate
                without loading a window: most DoG words); else issue the first window read
    LOAD   [9]  read the 3x3 pixels (all scales) around the centre into the window registers
    EXT    [1]  the 26-neighbour test of every middle scale in parallel (the paper's Extreme module, on
                the window registers) -> candidate mask; none -> IDLE
    LOAD   [10] the same read after an x/y move (no test; returns to DERIV)
    NEXT   [1]  next candidate scale of the mask (lowest first), or IDLE when none is left
    DERIV  [1]  g' and H' of eq. 4 from the window (scale mux), registered
    SOLVE  [11] adjugate, det, numerators A g' on the shared multipliers (8 issue steps + 3 latency)
    DIV    [9]  three restoring dividers in parallel, 9 quotient bits each (8 when the move threshold is the
                paper's 0.5); meanwhile the decision, the move target and its border / window tests are
                registered as soon as the quotient bits that decide them are known (:func:`divider_schedule`)
    DECIDE [1]  keep / reject (singular, moves, border, window) / move (x/y move -> LOAD, scale only -> DERIV),
                from registers
    CHECK  [8]  eq. 5 dot product and eq. 6-7 products (5 steps + 3 latency), then contrast and edge
    EMIT   [1+] the feature on ``o`` (waits for ``o.ready``)

Cycles per DoG word (:func:`kp_cycles`; measured by the tests; default configuration, the paper
preset's in brackets): border 1, non-candidate 2 (IDLE + PRE) or 12 (IDLE + PRE + LOAD + EXT) when its
window had to be tested. A candidate word costs ``12 + sum(check) + 1`` (the last NEXT finds the mask
empty), plus a 10-cycle window reload before a further candidate scale when the previous one moved in
x/y. One stability check (one candidate scale): 13 when singular, 23 (22) when rejected at its first
DECIDE (moves / border / window), 31 (30) when rejected by contrast or edge, 32 (31) when kept, each x/y
move +32 (+31) (reload + solve), a scale-only move +22 (+21); a check that follows one whose point moved
in x/y starts with the 10-cycle window reload. So one scale kept without a move is a 45 (44)-cycle word,
and the worst single check 138 (134) (reload + three x/y moves + kept; ``kp_cycles(cfg)["check_max"]``,
without output stalls); the paper reports 4 / 9 / 44-132. PRE exists because the end-of-frame flush of the
three DoG cascades delivers all octaves' last rows at once (1 word per pixel clock each): at 10 cycles
per word that would need 30 Kp cycles per pixel clock, more than the 21.7 available, and octave 2's
FIFO (512 words) would overflow; with PRE the average word costs about 3 cycles. EXT is a cycle of its
own, testing the window registers, so that no memory output feeds logic.

Arithmetic (widths derived from ``cfg`` by propagating worst-case bounds through the schedule, see
:func:`~hdl.kp.refine.kp_widths`): with ``M = dog_max - dog_min``: ``|g'| <= 2M``, ``|H'| <= 8M`` on the
diagonal and ``2M`` off it; with the default signed 9-bit DoG the cofactors need 26 bits, det 38, the
numerators 36 (+8 fraction); with the paper preset's 5-bit DoG 17, 26 and 24 (+8): the paper's 20.8.
Three signed multipliers (:class:`~hdl.kp.multipliers.SharedMultipliers`: 27 x 14 bits for signed 9-bit
DoG, 19 x 10 for 5-bit; the wide operand is a cofactor, tr^2 or det2, the narrow one an H'/g' entry, an
offset or a constant), operands muxed by a static schedule (``SOLVE_PROGRAM``, ``CHECK_PROGRAM``: 24 + 9
products) into registered operands, the products registered, accumulated into per-result registers (the
first product assigns, so nothing needs clearing): three register stages (``MUL_LATENCY``), so that
neither the operand multiplexer nor the accumulation shares a cycle with a multiplier. The division
(:class:`~hdl.kp.divider.OffsetDividers`): only ``|off| < 0.5`` needs an exact quotient (< 128 in Q.8);
a larger one only needs its sign. So ``frac`` restoring steps are enough: the first step decides ``|q| >=
2**(frac-1)``, and when it fails the other ``frac-1`` steps give the exact truncated quotient (one step
more when ``refine_margin`` moves the threshold off a power of two).

Feature order: Kp emits features in the order it finishes them: per octave in raster order of the
candidate centre (x, y - L), candidate scales of one centre lowest first, octaves interleaved as the
arbiter delivers their words. Tests compare after sorting by (octave, y, x, scale) like golden.

Cycle accounting outputs (:class:`~hdl.kp.counters.KpCounters`, for the report beside the paper's 4 / 9
/ 44-132): words and cycles per class (``border``, ``noncand`` = interior but no candidate, ``cand`` = at
least one candidate scale), the min/max cycles of one candidate word and of one stability check (one
candidate scale, from NEXT until its reject or until its feature is taken), and the count of every golden
outcome (``REASONS`` order). A word's cycles run from its accepting cycle up to the cycle before Kp is
ready again; waiting for ``o.ready`` counts into the candidate class.

Hierarchy: ``rowstore`` (:class:`~hdl.kp.rowstore.RowStore`: the row buffers ``rows<o>`` / ``pre<o>``,
the positions, the window registers), ``extreme`` (:class:`~hdl.kp.extremum.Extreme`), ``deriv``
(:class:`~hdl.kp.refine.Derivatives`), ``mul`` (:class:`~hdl.kp.multipliers.SharedMultipliers`), ``div``
(:class:`~hdl.kp.divider.OffsetDividers`) and ``counters`` (:class:`~hdl.kp.counters.KpCounters`); the
state machine and its registers (the candidate centre, the point refined, the derivatives and offsets,
the feature register) are in the Kp module itself. :class:`~hdl.kp.block.KpBlock` adds the FIFOs and
the arbiter (Fig. 3's DoG -> Kp path). Single clock domain ``sync``; the top level renames it to ``kp``.
"""

from __future__ import annotations

from amaranth.hdl import Array, Const, Module, Signal, signed
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from golden.kp import REASONS

from ..layouts import KP_STATS_INIT, dog_layout, feature_layout, kp_stats_layout
from .arbiter import arbiter_layout
from .counters import KpCounters
from .divider import OffsetDividers, divider_schedule
from .extremum import Extreme
from .multipliers import LANES, SharedMultipliers, operand_layout
from .refine import CHECK_PROGRAM, DERIV_NAMES, MUL_LATENCY, SOLVE_PROGRAM, Derivatives, kp_widths, signed_bits
from .rowstore import RowStore, row_store_bits

__all__ = ["Kp", "kp_cycles", "divider_schedule"]


def kp_cycles(cfg) -> dict:
    """Cycle costs of the state machine for ``cfg`` (see the module docstring); the tests measure them."""
    div = divider_schedule(cfg)[2]
    solve = len(SOLVE_PROGRAM) + MUL_LATENCY
    check = len(CHECK_PROGRAM) + MUL_LATENCY
    c = {
        "border": 1,                           # IDLE
        "quick": 2,                            # IDLE + PRE: the centre fails its own-pixel scale test
        "noncand": 12,                         # IDLE + PRE + LOAD (9 reads) + EXT (26-neighbour test)
        "check_singular": 2 + solve,           # NEXT + DERIV + SOLVE
        "reload": 10,                          # LOAD before a further scale when the previous point moved in x/y
    }
    c["check_reject"] = c["check_singular"] + div + 1            # ... + DIV + DECIDE (moves / border / window)
    c["check_contrast"] = c["check_reject"] + check               # ... + CHECK (contrast / edge reject, no move)
    c["check_keep"] = c["check_contrast"] + 1                     # ... + EMIT (accepted, no move, no stall)
    c["move_s"] = 1 + solve + div + 1                             # DERIV + SOLVE + DIV + DECIDE per scale-only move
    c["move_xy"] = c["reload"] + c["move_s"]                      # LOAD + the same per x/y move
    c["cand_keep"] = c["noncand"] + c["check_keep"] + 1           # one scale kept, no move, the final NEXT
    #: Worst single check (one candidate scale), no output stall: reload, three x/y moves, kept.
    c["check_max"] = c["reload"] + c["check_keep"] + 3 * c["move_xy"]
    return c


class Kp(wiring.Component):
    """The shared Kp block (see the module docstring).

    ``octaves``: the octaves this core serves (default all of ``cfg``); its input ``index`` numbers them
    0, 1, ... in that order, and its features carry the octave's own number."""

    def __init__(self, cfg, octaves=None):
        # SiftConfig guarantees kp_border >= lag (rows H-L..H-1 are never centres) and kp_frac_bits >= 2.
        self.cfg = cfg
        self.octaves = tuple(range(cfg.octaves)) if octaves is None else tuple(octaves)
        if not self.octaves or any(not 0 <= o < cfg.octaves for o in self.octaves):
            raise ValueError(f"octaves must name octaves of the configuration (0..{cfg.octaves - 1}), "
                             f"got {octaves!r}")
        self.lag = cfg.kp_lag
        self.rows = 2 * cfg.window_rows + 4
        self.lanes = LANES
        self.bounds = kp_widths(cfg)
        self.sizes = tuple(cfg.octave_size(o) for o in self.octaves)
        # row buffers: the DoG word and its middle scales' pre-test bits, ``rows`` rows per octave
        self.memory_bits = row_store_bits(cfg, self.sizes)
        super().__init__({
            "i": In(stream.Signature(arbiter_layout(len(self.octaves), dog_layout(cfg)))),
            "o": Out(stream.Signature(feature_layout(cfg))),
            "busy": Out(1),
            "stats": Out(kp_stats_layout(), init=KP_STATS_INIT),
        })

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        n, (wmax, hmax) = cfg.dog_count, map(max, zip(*self.sizes))

        # ---------------- state registers ----------------
        oc = Signal(range(max(2, len(self.sizes))))
        cx, cy, cslot = Signal(range(wmax + 1)), Signal(range(hmax + 1)), Signal(range(self.rows))   # the centre
        px, py, pslot = Signal(range(wmax + 1)), Signal(range(hmax + 1)), Signal(range(self.rows))   # the point
        ps = Signal(range(n))
        moves = Signal(range(cfg.max_moves + 1))
        cmask = Signal(n)
        win_centre = Signal()          # the window registers hold the block around the candidate centre
        load_then_deriv = Signal()     # LOAD returns to DERIV (after a move) instead of testing
        d_c = Signal(signed(signed_bits(self.bounds["c"])))     # D at (px, py, ps)
        opnd = Signal(operand_layout(cfg))      # the other derivatives there, and the offsets of the last solve
        accept, rows, extreme, deriv, mul, div, cnt = self._datapath(m, oc, px, py, ps, pslot, cy, opnd)
        result, low, edge_ok = self._result(m, oc, px, py, ps, moves, d_c, opnd, mul.acc)

        def finish(reason):
            """End the current candidate scale with ``reason`` (not for accepted: EMIT does that)."""
            m.d.comb += cnt.outcome.eq(REASONS.index(reason))
            m.next = "NEXT"

        def reload(centre):
            """Load the window around the point (``centre``: it is the candidate centre), then DERIV."""
            m.d.sync += [win_centre.eq(centre), load_then_deriv.eq(1)]
            m.d.comb += rows.load.eq(1)
            m.next = "LOAD"

        # ---------------- the state machine ----------------
        with m.FSM(name="kp"):
            with m.State("IDLE"):
                m.d.comb += self.i.ready.eq(1)
                with m.If(accept):
                    m.d.sync += [oc.eq(self.i.payload.index), cx.eq(rows.x), px.eq(rows.x), cy.eq(rows.y),
                                 py.eq(rows.y), cslot.eq(rows.slot), pslot.eq(rows.slot)]
                    with m.If(rows.interior):
                        m.d.sync += [load_then_deriv.eq(0), win_centre.eq(1)]
                        m.d.comb += rows.load.eq(1)
                        m.next = "PRE"

            with m.State("PRE"):
                # the centre's stored scale test; meanwhile the window load issues its first read
                with m.If(rows.pre == 0):
                    m.d.comb += cnt.quick.eq(1)
                    m.next = "IDLE"
                with m.Else():
                    m.d.comb += rows.step.eq(1)
                    m.next = "LOAD"

            with m.State("LOAD"):
                m.d.comb += rows.step.eq(1)
                with m.If(rows.loaded):
                    with m.If(load_then_deriv):
                        m.next = "DERIV"
                    with m.Else():
                        m.next = "EXT"

            with m.State("EXT"):
                # The 26-neighbour test of every middle scale at once, from the window registers (the
                # memory's read data only ever reaches registers: its clock-to-out is most of a cycle).
                m.d.sync += cmask.eq(extreme.mask)
                with m.If(extreme.mask == 0):
                    m.d.comb += cnt.noncand.eq(1)
                    m.next = "IDLE"
                with m.Else():
                    m.d.comb += cnt.cand.eq(1)
                    m.next = "NEXT"

            with m.State("NEXT"):
                m.d.sync += [px.eq(cx), py.eq(cy), pslot.eq(cslot), moves.eq(0)]
                m.d.comb += cnt.check.eq(1)
                with m.If(cmask == 0):
                    m.d.comb += cnt.cand_done.eq(1)
                    m.next = "IDLE"
                with m.Else():
                    for s in range(1, n - 1):
                        with (m.If(cmask[s]) if s == 1 else m.Elif(cmask[s])):
                            m.d.sync += [ps.eq(s), cmask[s].eq(0)]
                    with m.If(win_centre):
                        m.next = "DERIV"
                    with m.Else():
                        reload(1)

            with m.State("DERIV"):
                m.d.sync += [d_c.eq(deriv.c)] + [opnd[k].eq(getattr(deriv, k)) for k in DERIV_NAMES if k != "c"]
                if cfg.refine:
                    m.d.comb += mul.solve.eq(1)
                    m.next = "SOLVE"
                else:
                    m.d.comb += mul.check.eq(1)
                    m.d.sync += [opnd[f"off{k}"].eq(0) for k in range(3)]
                    m.next = "CHECK"

            with m.State("SOLVE"):
                m.d.comb += mul.issue.eq(1)
                with m.If(mul.solve_last):          # the accumulators are final here
                    with m.If(mul.acc.det == 0):
                        finish("singular")
                    with m.Else():
                        m.d.comb += div.start.eq(1)
                        m.next = "DIV"

            with m.State("DIV"):
                with m.If(div.done):
                    m.next = "DECIDE"

            with m.State("DECIDE"):
                with m.If(div.big == 0):
                    m.d.sync += [opnd[f"off{k}"].eq(div.off[k]) for k in range(3)]
                    m.d.comb += mul.check.eq(1)
                    m.next = "CHECK"
                with m.Elif(moves >= cfg.max_moves):
                    finish("moves")
                with m.Elif(div.out_border):
                    finish("border")
                with m.Elif(div.out_window):
                    finish("window")
                with m.Else():
                    m.d.sync += [px.eq(div.nx), py.eq(div.ny), ps.eq(div.ns), moves.eq(moves + 1)]
                    with m.If(div.step_y > 0):
                        m.d.sync += pslot.eq(rows.slot_down)
                    with m.Elif(div.step_y < 0):
                        m.d.sync += pslot.eq(rows.slot_up)
                    with m.If(div.big[0] | div.big[1]):
                        reload(0)
                    with m.Else():
                        m.next = "DERIV"

            with m.State("CHECK"):
                m.d.comb += mul.issue.eq(1)
                with m.If(mul.check_last):
                    m.d.sync += self.o.payload.eq(result)       # the feature register
                    m.next = "EMIT"
                    if cfg.stability:
                        with m.If(low):
                            finish("contrast")
                        with m.Elif(~edge_ok):
                            finish("edge")

            with m.State("EMIT"):
                m.d.comb += self.o.valid.eq(1)
                with m.If(self.o.ready):
                    m.d.comb += cnt.outcome.eq(REASONS.index("accepted"))
                    m.next = "NEXT"
        return m

    def _datapath(self, m, oc, px, py, ps, pslot, cy, opnd):
        """The components around the state machine, wired to the ports, to each other and to the state
        registers: ``(accept, rows, extreme, deriv, mul, div, counters)``, ``accept``: a word is taken."""
        cfg = self.cfg
        accept = Signal()
        m.d.comb += [accept.eq(self.i.valid & self.i.ready), self.busy.eq(~self.i.ready)]
        m.submodules.rowstore = rows = RowStore(cfg, self.sizes)
        m.submodules.extreme = extreme = Extreme(cfg)
        m.submodules.deriv = deriv = Derivatives(cfg)
        m.submodules.mul = mul = SharedMultipliers(cfg)
        m.submodules.div = div = OffsetDividers(cfg, self.sizes)
        m.submodules.counters = cnt = KpCounters()
        m.d.comb += [rows.word.eq(self.i.payload.payload), rows.octave.eq(self.i.payload.index),
                     rows.write.eq(accept), rows.rd_octave.eq(oc), rows.win_x.eq(px), rows.win_slot.eq(pslot),
                     extreme.window.eq(rows.window), deriv.window.eq(rows.window), deriv.scale.eq(ps),
                     mul.operands.eq(opnd),
                     div.det.eq(mul.acc.det), div.n0.eq(mul.acc.n0), div.n1.eq(mul.acc.n1), div.n2.eq(mul.acc.n2),
                     div.x.eq(px), div.y.eq(py), div.scale.eq(ps), div.centre_y.eq(cy), div.octave.eq(oc),
                     cnt.word.eq(accept), cnt.border.eq(accept & ~rows.interior), self.stats.eq(cnt.stats)]
        return accept, rows, extreme, deriv, mul, div, cnt

    def _result(self, m, oc, px, py, ps, moves, d_c, opnd, acc):
        """Eq. 5-7 from the check's results, combinational: ``(feature, low, edge_ok)``: the feature of the
        point (its contrast ``(D << frac) + (g' . off) >> 3``, Q.frac, floor), ``|contrast| <
        contrast_threshold_fx``, and the integer edge test ``det2 > 0 and tr^2 r < (r+1)^2 det2``."""
        cfg = self.cfg
        result = Signal(feature_layout(cfg))
        low = Signal()
        edge_ok = Signal()
        octave_number = Array(Const(o, range(max(2, cfg.octaves))) for o in self.octaves)   # local -> global
        m.d.comb += [result.octave.eq(octave_number[oc]), result.scale.eq(ps), result.x.eq(px), result.y.eq(py),
                     result.off_x.eq(opnd.off0), result.off_y.eq(opnd.off1), result.off_s.eq(opnd.off2),
                     result.contrast.eq((d_c << cfg.kp_frac_bits) + (acc.dot >> 3)), result.moves.eq(moves),
                     low.eq((result.contrast < cfg.contrast_threshold_fx)
                            & (result.contrast > -cfg.contrast_threshold_fx)),
                     edge_ok.eq((acc.det2 > 0) & (acc.lhs < acc.rhs))]
        return result, low, edge_ok
