"""The dividers of the Kp block (III-B eq. 4): the three offsets ``off_q = trunc(-n_q * 2**frac / det)``
by restoring division, and the move decision taken from them while they run.

Only ``|off| < T`` (``T = cfg.refine_threshold_fx``) needs an exact quotient: a larger one only moves
the point, by its sign. :class:`OffsetDividers` takes ``nbits`` quotient steps (:func:`divider_schedule`)
and registers, as soon as the quotient bits that decide it are known, whether each axis moves, the move
target and its border / window tests, so that Kp's DECIDE acts on registers alone. Checked against
Python's integer division in ``tests/test_hdl_kp_parts.py``.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from .refine import kp_widths, shift_in_one, signed_bits

__all__ = ["OffsetDividers", "divider_schedule"]


def divider_schedule(cfg) -> tuple:
    """``(nbits, k_z, div_len)`` of the DIV state. ``nbits`` restoring steps: the quotient is exact
    below ``2**nbits`` and has its top bit set above, enough to compare with ``T =
    cfg.refine_threshold_fx`` (``frac`` steps when ``T = 2**(frac-1)``, one more otherwise). Step
    ``k_z`` produces T's lowest set bit, after which ``q >= T`` is known; three register stages follow
    (the decision, the move target, its border / window tests), so DIV lasts ``div_len`` cycles."""
    frac = cfg.kp_frac_bits
    T = cfg.refine_threshold_fx
    nbits = frac if T == 1 << (frac - 1) else frac + 1
    z = (T & -T).bit_length() - 1
    k_z = nbits - 1 - z
    return nbits, k_z, max(nbits, k_z + 4)


class OffsetDividers(wiring.Component):
    """Three restoring dividers in parallel and the move decision (see the module docstring).

    ``sizes``: ``(width, height)`` of each octave of the Kp core. ``start`` (one cycle) loads the
    numerators ``n0..n2`` (eq. 4's ``A g'``, not negated) and ``det`` (non-zero); the division then runs
    by itself for ``div_len`` cycles (:func:`divider_schedule`), ``done`` high in the last of them. From
    then until the next ``start`` (inputs ``x``, ``y``, ``scale``, ``centre_y``, ``octave`` held since
    ``start``):

    * ``off[k]``: the quotient ``trunc(-n_k * 2**frac / det)``, exact when ``|off[k]| < T``;
    * ``big[k]``: ``|off[k]| >= T``, axis k moves by the sign of its offset; ``step_y``: y's step (-1, 0, 1);
    * ``nx``, ``ny``, ``ns``: the point (``x``, ``y``, ``scale``) plus every axis's step;
    * ``out_border``: that target is closer than ``kp_border`` to an edge of octave ``octave``, or at
      scale 0 or ``dog_count - 1``; ``out_window``: it is more than ``window_rows`` rows from ``centre_y``.
    """

    def __init__(self, cfg, sizes):
        self.cfg = cfg
        self.sizes = tuple(sizes)
        self.nbits, self.k_z, self.div_len = divider_schedule(cfg)
        b = kp_widths(cfg)
        x_shape = unsigned(max(w for w, _ in self.sizes).bit_length())
        y_shape = unsigned(max(h for _, h in self.sizes).bit_length())
        s_shape = unsigned((cfg.dog_count - 1).bit_length())
        super().__init__({
            "start": In(1), "done": Out(1),
            "det": In(signed(signed_bits(b["det"]))),
            **{f"n{k}": In(signed(signed_bits(b[f"n{k}"]))) for k in range(3)},
            "x": In(x_shape), "y": In(y_shape), "scale": In(s_shape), "centre_y": In(y_shape),
            "octave": In(range(max(2, len(self.sizes)))),
            "off": Out(data.ArrayLayout(signed(self.nbits + 1), 3)),
            "big": Out(3), "step_y": Out(signed(2)),
            "nx": Out(signed(x_shape.width + 2)), "ny": Out(signed(y_shape.width + 2)),
            "ns": Out(signed(s_shape.width + 2)),
            "out_border": Out(1), "out_window": Out(1),
        })

    def elaborate(self, platform):
        cfg = self.cfg
        m = Module()
        n, b = cfg.dog_count, cfg.kp_border
        frac = cfg.kp_frac_bits
        T = cfg.refine_threshold_fx
        nbits, k_z, div_len = self.nbits, self.k_z, self.div_len
        z = nbits - 1 - k_z
        B = kp_widths(cfg)
        num_bits = int(B["num"]).bit_length()
        dd_bits = (int(B["det"]) << (nbits - 1)).bit_length()
        rem = [Signal(unsigned(num_bits), name=f"rem{k}") for k in range(3)]
        quo = [Signal(unsigned(nbits), name=f"quo{k}") for k in range(3)]
        qneg = [Signal(name=f"qneg{k}") for k in range(3)]
        dd = Signal(unsigned(dd_bits))
        div_k = Signal(range(div_len + 1), init=div_len)      # div_len: idle
        det, nums = self.det, [self.n0, self.n1, self.n2]
        with m.If(self.start):
            for k in range(3):
                nk = nums[k]
                m.d.sync += [rem[k].eq(Mux(nk < 0, -nk, nk) << frac), qneg[k].eq((nk > 0) ^ (det < 0)),
                             quo[k].eq(0)]
            m.d.sync += [dd.eq(Mux(det < 0, -det, det) << (nbits - 1)), div_k.eq(0)]
        with m.Elif(div_k != div_len):
            m.d.sync += [dd.eq(dd >> 1), div_k.eq(div_k + 1)]
            with m.If(div_k < nbits):
                for k in range(3):
                    with m.If(rem[k] >= dd):
                        m.d.sync += [rem[k].eq(rem[k] - dd), quo[k].eq(shift_in_one(quo[k]))]
                    with m.Else():
                        m.d.sync += quo[k].eq(quo[k] << 1)
        m.d.comb += self.done.eq(div_k == div_len - 1)
        m.d.comb += [self.off[k].eq(Mux(qneg[k], -quo[k], quo[k])) for k in range(3)]

        # The decision, registered one stage at a time after step k_z: big -> the target -> its tests.
        big = self.big
        with m.If(div_k == k_z + 1):             # quo = q >> z here
            m.d.sync += [big[k].eq(quo[k] >= (T >> z)) for k in range(3)]
        with m.If(div_k == k_z + 2):
            m.d.sync += [self.step_y.eq(Mux(big[1], Mux(qneg[1], -1, 1), 0)),
                         self.nx.eq(self.x + Mux(big[0], Mux(qneg[0], -1, 1), 0)),
                         self.ny.eq(self.y + Mux(big[1], Mux(qneg[1], -1, 1), 0)),
                         self.ns.eq(self.scale + Mux(big[2], Mux(qneg[2], -1, 1), 0))]
        nx, ny, ns = self.nx, self.ny, self.ns
        with m.If(div_k == k_z + 3):
            with m.Switch(self.octave):
                for o, (w, h) in enumerate(self.sizes):
                    with m.Case(o):
                        m.d.sync += self.out_border.eq((nx < b) | (nx > w - 1 - b) | (ny < b) | (ny > h - 1 - b)
                                                       | (ns < 1) | (ns > n - 2))
            m.d.sync += self.out_window.eq((ny - self.centre_y > cfg.window_rows)
                                           | (ny - self.centre_y < -cfg.window_rows))
        return m
