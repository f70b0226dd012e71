"""The location-refinement arithmetic of the Kp block (III-B eq. 4-7, IV-C3): exact integer derivatives
(:class:`Derivatives`), the static schedules of the three shared multipliers (:data:`SOLVE_PROGRAM`,
:data:`CHECK_PROGRAM`) and the worst-case bound of every intermediate (:func:`kp_widths`), bit-exact with
:mod:`golden.kp`. :class:`~hdl.kp.multipliers.SharedMultipliers` runs the schedules; :mod:`hdl.kp.core`
sequences it all.
"""

from __future__ import annotations

from dataclasses import dataclass

from amaranth.hdl import Cat, Const, Module, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..layouts import dog_shape

__all__ = ["Op", "SOLVE_PROGRAM", "CHECK_PROGRAM", "MUL_LATENCY", "check_program", "kp_widths", "signed_bits",
           "Derivatives", "DERIV_NAMES", "shift_in_one"]


@dataclass(frozen=True)
class Op:
    dest: str
    sign: int      # +1: accumulate the product, -1: subtract it
    a: str
    b: str


def _steps(*rows):
    return [[Op(*t) for t in row] for row in rows]


#: Cycles from issuing a product (its operands selected) to its accumulator holding it: operand
#: registers, the registered multiplier, the accumulate stage (each a register: timing).
MUL_LATENCY = 3

#: Eq. 4 on 3 multipliers. H' = [[a b c] [b e f] [c f i]], g' = (g0, g1, g2); A = adjugate(H').
#: A product issued at step k is visible in its accumulator at step k + MUL_LATENCY; the schedule
#: respects that (A0x, last issued at step 1, are used from step 4; A11/A12/A22, last issued at step 3,
#: from step 6) and no step writes one accumulator twice (:func:`check_program` verifies both).
SOLVE_PROGRAM = _steps(
    [("A00", +1, "e", "i"), ("A01", +1, "c", "f"), ("A02", +1, "b", "f")],
    [("A00", -1, "f", "f"), ("A01", -1, "b", "i"), ("A02", -1, "c", "e")],
    [("A11", +1, "a", "i"), ("A12", +1, "b", "c"), ("A22", +1, "a", "e")],
    [("A11", -1, "c", "c"), ("A12", -1, "a", "f"), ("A22", -1, "b", "b")],
    [("det", +1, "A00", "a"), ("n0", +1, "A00", "g0"), ("n1", +1, "A01", "g0")],
    [("det", +1, "A01", "b"), ("n0", +1, "A01", "g1"), ("n2", +1, "A02", "g0")],
    [("det", +1, "A02", "c"), ("n1", +1, "A11", "g1"), ("n2", +1, "A12", "g1")],
    [("n0", +1, "A02", "g2"), ("n1", +1, "A12", "g2"), ("n2", +1, "A22", "g2")],
)

#: Eq. 5-7: dot = g' . off, tr^2, det2 = a e - b^2, then tr^2 r and det2 (r+1)^2.
CHECK_PROGRAM = _steps(
    [("trsq", +1, "tr", "tr"), ("det2", +1, "a", "e"), ("dot", +1, "g0", "off0")],
    [("det2", -1, "b", "b"), ("dot", +1, "g1", "off1")],
    [("dot", +1, "g2", "off2")],
    [("lhs", +1, "trsq", "r")],
    [("rhs", +1, "det2", "r1sq")],
)


def check_program(prog, lanes: int = 3, inputs=()) -> None:
    """Raise ``AssertionError`` unless ``prog`` fits ``lanes`` multipliers, writes each accumulator at
    most once per step, and reads an accumulator only ``MUL_LATENCY`` steps after its last product."""
    last = {}
    for k, step in enumerate(prog):
        dests = [op.dest for op in step]
        assert len(step) <= lanes and len(dests) == len(set(dests)), f"step {k}: {dests}"
        for op in step:
            for src in (op.a, op.b):
                if src in last:
                    assert k >= last[src] + MUL_LATENCY, f"step {k} reads {src}, last written at step {last[src]}"
        for op in step:
            last[op.dest] = k


check_program(SOLVE_PROGRAM)
check_program(CHECK_PROGRAM)


def signed_bits(bound: int) -> int:
    """Width of a signed value with ``|v| <= bound``."""
    return int(bound).bit_length() + 1


def kp_widths(cfg) -> dict:
    """Worst-case magnitude of every Kp intermediate, derived from ``cfg`` (bounds, not widths)."""
    span = cfg.dog_max - cfg.dog_min
    frac = cfg.kp_frac_bits
    b = {"c": max(cfg.dog_max, -cfg.dog_min), "g0": 2 * span, "g1": 2 * span, "g2": 2 * span,
         "a": 8 * span, "e": 8 * span, "i": 8 * span, "b": 2 * span, "cc": 2 * span, "f": 2 * span,
         "off0": cfg.refine_threshold_fx - 1, "off1": cfg.refine_threshold_fx - 1, "off2": cfg.refine_threshold_fx - 1,
         "tr": 16 * span, "r": cfg.edge_r, "r1sq": (cfg.edge_r + 1) ** 2}
    b["c_h"] = b.pop("cc")      # H' entry c (hxs); "c" alone is the centre DoG value
    # A partial sum never exceeds the sum of its products' bounds; the schedules only read an
    # accumulator after its last product, so processing the ops in order is enough.
    for prog in (SOLVE_PROGRAM, CHECK_PROGRAM):
        for step in prog:
            for op in step:
                b[op.dest] = b.get(op.dest, 0) + _src_bound(b, op.a) * _src_bound(b, op.b)
    b["num"] = max(b["n0"], b["n1"], b["n2"]) << frac
    return b


def _src_bound(b, name):
    return b["c_h"] if name == "c" else b[name]


#: Outputs of :class:`Derivatives`; ``c`` is the centre value, ``c_h`` the H' entry d2D/dx ds.
DERIV_NAMES = ("c", "g0", "g1", "g2", "a", "b", "c_h", "e", "f", "i", "tr")


class Derivatives(wiring.Component):
    """g' and H' of eq. 4 at scale ``scale`` of the 3x3 window (exact integers, see golden.kp).

    ``window`` as for :class:`Extreme`; outputs (combinational, widths from :func:`kp_widths`): ``c``
    (the centre D), ``g0..g2`` (``2 (D(+1) - D(-1))`` along x, y, s), the H' entries ``a`` = xx, ``b`` = xy,
    ``c_h`` = xs, ``e`` = yy, ``f`` = ys, ``i`` = ss, and ``tr = a + e`` (eq. 6).
    """

    def __init__(self, cfg):
        self.cfg = cfg
        b = kp_widths(cfg)
        word = data.ArrayLayout(dog_shape(cfg), cfg.dog_count)
        members = {"window": In(data.ArrayLayout(word, 9)), "scale": In(range(cfg.dog_count))}
        for k in DERIV_NAMES:
            members[k] = Out(signed(signed_bits(b[k])))
        super().__init__(members)

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        n = cfg.dog_count
        vsel = {}
        for ds in (-1, 0, 1):
            for dy in range(3):
                for dx in range(3):
                    vsel[ds, dy, dx] = Signal(dog_shape(cfg), name=f"v{ds + 1}{dy}{dx}")
        with m.Switch(self.scale):
            for s in range(1, n - 1):
                with m.Case(s):
                    for (ds, dy, dx), v in vsel.items():
                        m.d.comb += v.eq(self.window[dy * 3 + dx][s + ds])

        def at(ds, dy, dx):    # offsets -1..1 on every axis
            return vsel[ds, dy + 1, dx + 1]

        m.d.comb += [
            self.c.eq(at(0, 0, 0)),
            self.g0.eq(2 * (at(0, 0, 1) - at(0, 0, -1))),
            self.g1.eq(2 * (at(0, 1, 0) - at(0, -1, 0))),
            self.g2.eq(2 * (at(1, 0, 0) - at(-1, 0, 0))),
            self.a.eq(4 * (at(0, 0, 1) + at(0, 0, -1) - 2 * at(0, 0, 0))),
            self.e.eq(4 * (at(0, 1, 0) + at(0, -1, 0) - 2 * at(0, 0, 0))),
            self.i.eq(4 * (at(1, 0, 0) + at(-1, 0, 0) - 2 * at(0, 0, 0))),
            self.b.eq(at(0, 1, 1) - at(0, -1, 1) - at(0, 1, -1) + at(0, -1, -1)),
            self.c_h.eq(at(1, 0, 1) - at(-1, 0, 1) - at(1, 0, -1) + at(-1, 0, -1)),
            self.f.eq(at(1, 1, 0) - at(-1, 1, 0) - at(1, -1, 0) + at(-1, -1, 0)),
            self.tr.eq(self.a + self.e),
        ]
        return m


def shift_in_one(q):
    """``(q << 1) | 1`` at the width of ``q`` (a restoring divider's quotient step)."""
    return Cat(Const(1, 1), q[:-1])

