"""hdl.arith: constant products as shifts and adds are exact."""

import random

import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.sim import Simulator

from hdl.arith import const_mul, csd_digits


@pytest.mark.parametrize("c", list(range(0, 600)) + [2**16 - 1, 0x5555, 0xAAAA, 40503, 2**20 + 1])
def test_csd_digits_sum_to_the_constant_without_adjacent_digits(c):
    digits = csd_digits(c)
    assert sum(d << s for s, d in digits) == c
    shifts = [s for s, _ in digits]
    assert all(b - a >= 2 for a, b in zip(shifts, shifts[1:]))
    assert len(digits) <= (c.bit_length() + 2) // 2


def test_const_mul_equals_the_product():
    rng = random.Random(1)
    consts = [0, 1, 2, 3, 7, 14, 68, 115, 255, 40503, 65535] + [rng.randrange(1, 1 << 18) for _ in range(8)]
    x = Signal(unsigned(12))
    outs = [Signal(unsigned(12 + max(1, c.bit_length())), name=f"p{i}") for i, c in enumerate(consts)]
    m = Module()
    m.d.comb += [o.eq(const_mul(x, c)) for o, c in zip(outs, consts)]
    xs = [0, 1, 4095, 2048, 1234] + [rng.randrange(4096) for _ in range(20)]
    bad = []

    async def bench(ctx):
        for v in xs:
            ctx.set(x, v)
            for o, c in zip(outs, consts):
                if ctx.get(o) != v * c:
                    bad.append((v, c, ctx.get(o)))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    assert not bad, bad[:5]


def test_const_mul_of_a_signed_value():
    """A signed operand (the sampler's grid origin: ``15 (B - A)``): exact for negative values too."""
    consts = [0, 1, 3, 15, 40503]
    x = Signal(signed(12))
    outs = [Signal(signed(13 + max(1, c.bit_length())), name=f"q{i}") for i, c in enumerate(consts)]
    m = Module()
    m.d.comb += [o.eq(const_mul(x, c)) for o, c in zip(outs, consts)]
    bad = []

    async def bench(ctx):
        for v in (-2048, -1, 0, 1, 2047, -1234, 777):
            ctx.set(x, v)
            bad.extend((v, c, ctx.get(o)) for o, c in zip(outs, consts) if ctx.get(o) != v * c)

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    assert not bad, bad[:5]
