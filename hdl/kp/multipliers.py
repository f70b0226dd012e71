"""The shared multiplier unit of the Kp block (III-B eq. 4-7): three signed multipliers running the
static schedules :data:`~hdl.kp.refine.SOLVE_PROGRAM` and :data:`~hdl.kp.refine.CHECK_PROGRAM` into
per-result accumulators.

:class:`SharedMultipliers` is exact integer arithmetic: after a program its accumulators hold the sums
the program describes (the adjugate, det and numerators of eq. 4; the dot product of eq. 5 and the
products of eq. 6-7), checked against a Python evaluation of the same programs in
``tests/test_hdl_kp_parts.py``.
"""

from __future__ import annotations

from amaranth.hdl import Const, Module, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from .refine import CHECK_PROGRAM, MUL_LATENCY, SOLVE_PROGRAM, kp_widths, signed_bits

__all__ = ["SharedMultipliers", "OPERANDS", "ACCUMULATORS", "operand_layout", "accumulator_layout", "LANES"]

#: Multipliers of the unit (the schedules are written for 3).
LANES = 3

#: Inputs the programs read besides their own accumulators and the constants ``r`` and ``r1sq``: the
#: derivatives of :class:`~hdl.kp.refine.Derivatives` (``c_h`` is the programs' ``c``: the H' entry
#: xs) and the offsets of the last solve.
OPERANDS = ("g0", "g1", "g2", "a", "b", "c_h", "e", "f", "i", "tr", "off0", "off1", "off2")

#: Results, in the order the programs first write them.
ACCUMULATORS = tuple(dict.fromkeys(op.dest for prog in (SOLVE_PROGRAM, CHECK_PROGRAM)
                                   for step in prog for op in step))


def operand_layout(cfg) -> data.StructLayout:
    """The unit's ``operands``: each at the width of its worst case (:func:`~hdl.kp.refine.kp_widths`)."""
    b = kp_widths(cfg)
    return data.StructLayout({k: signed(signed_bits(b[k])) for k in OPERANDS})


def accumulator_layout(cfg) -> data.StructLayout:
    """The unit's ``acc``: every result at the width of its worst case."""
    b = kp_widths(cfg)
    return data.StructLayout({k: signed(signed_bits(b[k])) for k in ACCUMULATORS})


class SharedMultipliers(wiring.Component):
    """Three shared signed multipliers and their accumulators (see the Kp module docstring, Arithmetic).

    The programs are one static schedule: ``SOLVE_PROGRAM``, ``MUL_LATENCY`` empty steps, then
    ``CHECK_PROGRAM`` and ``MUL_LATENCY`` empty steps, addressed by a step counter. ``solve`` sets it to
    the solve's first step, ``check`` to the check's; ``issue`` issues the step it addresses (each
    product: operands selected into registers, the registered product, accumulated: ``MUL_LATENCY``
    register stages; the first product of a result in a program assigns it, so nothing needs clearing)
    and advances it. ``solve_last`` / ``check_last``: the counter addresses the last step of the solve /
    of the check, the cycle in which, issued, every result of that program is final (``acc``, registers).
    ``operands`` must hold still while a program runs.
    """

    def __init__(self, cfg):
        self.cfg = cfg
        self.check_start = len(SOLVE_PROGRAM) + MUL_LATENCY
        self.steps = len(SOLVE_PROGRAM) + len(CHECK_PROGRAM) + 2 * MUL_LATENCY
        super().__init__({
            "operands": In(operand_layout(cfg)),
            "solve": In(1), "check": In(1), "issue": In(1),
            "solve_last": Out(1), "check_last": Out(1),
            "acc": Out(accumulator_layout(cfg)),
        })

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        B = kp_widths(cfg)
        gap = [[] for _ in range(MUL_LATENCY)]
        steps = SOLVE_PROGRAM + gap + CHECK_PROGRAM + gap
        src = {k: self.operands[k] for k in OPERANDS}
        src["r"] = Const(cfg.edge_r, signed(signed_bits(cfg.edge_r)))
        src["r1sq"] = Const((cfg.edge_r + 1) ** 2, signed(signed_bits((cfg.edge_r + 1) ** 2)))
        accs = {k: Signal(signed(signed_bits(B[k])), name=f"acc_{k}") for k in ACCUMULATORS}
        m.d.comb += [self.acc[k].eq(v) for k, v in accs.items()]
        src.update(accs)

        def s_of(name):
            return src["c_h"] if name == "c" else src[name]

        firsts = set()           # (step, result): the result's first product in its program
        for base, prog in ((0, SOLVE_PROGRAM), (self.check_start, CHECK_PROGRAM)):
            seen = set()
            for k, step in enumerate(prog):
                dests = [op.dest for op in step]
                assert len(dests) == len(set(dests)) and len(step) <= LANES
                for op in step:
                    if op.dest not in seen:
                        firsts.add((base + k, op.dest))
                        seen.add(op.dest)
        wa = max(len(s_of(op.a)) for st in steps for op in st)
        wb = max(len(s_of(op.b)) for st in steps for op in st)
        mul_a = [Signal(signed(wa), name=f"mul{j}_a") for j in range(LANES)]
        mul_b = [Signal(signed(wb), name=f"mul{j}_b") for j in range(LANES)]
        op_a = [Signal(signed(wa), name=f"mul{j}_ra") for j in range(LANES)]
        op_b = [Signal(signed(wb), name=f"mul{j}_rb") for j in range(LANES)]
        prod = [Signal(signed(wa + wb), name=f"mul{j}_p") for j in range(LANES)]
        pc = Signal(range(len(steps) + 1))
        pc_d = Signal(range(len(steps) + 1))
        pc_dd = Signal(range(len(steps) + 1))
        issue_d = Signal()
        issue_dd = Signal()
        with m.If(self.solve):
            m.d.sync += pc.eq(0)
        with m.Elif(self.check):
            m.d.sync += pc.eq(self.check_start)
        with m.Elif(self.issue):
            m.d.sync += pc.eq(pc + 1)
        m.d.comb += [self.solve_last.eq(pc == len(SOLVE_PROGRAM) + MUL_LATENCY - 1),
                     self.check_last.eq(pc == self.check_start + len(CHECK_PROGRAM) + MUL_LATENCY - 1)]
        with m.Switch(pc):
            for k, step in enumerate(steps):
                if step:
                    with m.Case(k):
                        for j, op in enumerate(step):
                            m.d.comb += [mul_a[j].eq(s_of(op.a)), mul_b[j].eq(s_of(op.b))]
        # MUL_LATENCY = 3 stages, each a register (timing): the selected operands, the product, the
        # accumulated sum.
        m.d.sync += [op_a[j].eq(mul_a[j]) for j in range(LANES)]
        m.d.sync += [op_b[j].eq(mul_b[j]) for j in range(LANES)]
        m.d.sync += [prod[j].eq(op_a[j] * op_b[j]) for j in range(LANES)]
        m.d.sync += [pc_d.eq(pc), issue_d.eq(self.issue), pc_dd.eq(pc_d), issue_dd.eq(issue_d)]
        with m.If(issue_dd):
            with m.Switch(pc_dd):
                for k, step in enumerate(steps):
                    if step:
                        with m.Case(k):
                            for j, op in enumerate(step):
                                acc = accs[op.dest]
                                p = prod[j] if op.sign > 0 else -prod[j]
                                m.d.sync += acc.eq(p if (k, op.dest) in firsts else acc + p)
        return m
