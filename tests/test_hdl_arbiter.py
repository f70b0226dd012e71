# amaranth: UnusedElaboratable=no
"""LowestFirstArbiter (hdl/kp/arbiter.py): lowest input first, no starvation, back-pressure honoured."""

import random

import pytest
from amaranth.hdl import unsigned
from amaranth.lib import data
from amaranth.sim import Simulator

from hdl.kp.arbiter import LowestFirstArbiter, arbiter_layout

LAYOUT = data.StructLayout({"v": unsigned(12)})


def run(n, items, *, gaps=None, stall=0.0, seed=0, start_delay=0):
    """Drive ``items[k]`` into input k (input k idles with probability ``gaps[k]``), collect the output.

    Returns ``(out, grants)``: ``out`` = [(index, v)], ``grants`` = per transfer the input valids seen in
    that cycle, so the priority rule can be checked.
    """
    dut = LowestFirstArbiter(n, LAYOUT)
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    rng = random.Random(seed)
    gaps = gaps or [0.0] * n
    total = sum(len(x) for x in items)
    out, grants = [], []

    def source(k):
        async def tb(ctx):
            for _ in range(start_delay):
                await ctx.tick()
            for v in items[k]:
                while gaps[k] and rng.random() < gaps[k]:
                    ctx.set(dut.i[k].valid, 0)
                    await ctx.tick()
                ctx.set(dut.i[k].payload, {"v": v})
                ctx.set(dut.i[k].valid, 1)
                await ctx.tick().until(dut.i[k].ready)
            ctx.set(dut.i[k].valid, 0)
        return tb

    async def monitor(ctx):
        while True:
            sampled = await ctx.tick().sample(*[dut.i[k].valid for k in range(n)],
                                               *[dut.i[k].ready for k in range(n)])
            valids, readys = sampled[2:2 + n], sampled[2 + n:]
            taken = [k for k in range(n) if valids[k] and readys[k]]
            assert len(taken) <= 1
            if taken:
                grants.append((taken[0], tuple(valids)))

    async def sink(ctx):
        while len(out) < total:
            ready = 0 if (stall and rng.random() < stall) else 1
            ctx.set(dut.o.ready, ready)
            _, _, valid, payload = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            if valid and ready:
                out.append((int(payload.index), int(payload.payload.v)))
        ctx.set(dut.o.ready, 0)
    for k in range(n):
        sim.add_testbench(source(k), background=True)
    sim.add_testbench(monitor, background=True)
    sim.add_testbench(sink)
    sim.run()
    return out, grants


def test_lowest_served_first():
    """All three inputs hold data from the start: input 0 is drained first, then 1, then 2."""
    items = [[100 + j for j in range(6)], [200 + j for j in range(6)], [300 + j for j in range(6)]]
    out, grants = run(3, items, start_delay=2)
    assert out == [(k, v) for k in range(3) for v in items[k]]
    assert all(not any(valids[:k]) for k, valids in grants)


def test_no_starvation_and_order():
    """Lower inputs with gaps: the higher ones are served in the gaps; each input keeps its order and
    every grant goes to the lowest input valid in that cycle."""
    items = [list(range(k * 1000, k * 1000 + 40)) for k in range(3)]
    out, grants = run(3, items, gaps=[0.5, 0.5, 0.0], seed=3)
    assert sorted(out) == sorted((k, v) for k in range(3) for v in items[k])
    for k in range(3):
        assert [v for i, v in out if i == k] == items[k]
    assert all(not any(valids[:k]) for k, valids in grants)
    # Input 2, always valid, is served long before inputs 0/1 run dry.
    first2 = next(j for j, (i, _) in enumerate(out) if i == 2)
    assert first2 < len(items[0]), first2


def test_back_pressure():
    """A sink that refuses half the time: nothing lost, duplicated or reordered per input."""
    items = [list(range(k * 1000, k * 1000 + 30)) for k in range(4)]
    out, grants = run(4, items, gaps=[0.3, 0.3, 0.3, 0.3], stall=0.5, seed=5)
    for k in range(4):
        assert [v for i, v in out if i == k] == items[k]
    assert all(not any(valids[:k]) for k, valids in grants)


def test_single_input():
    out, _ = run(1, [[1, 2, 3]], stall=0.3)
    assert out == [(0, 1), (0, 2), (0, 3)]


def test_index_width_and_bad_count():
    """The index field is exactly as wide as the input count needs (1 bit for one or two inputs)."""
    pay = data.StructLayout({"v": unsigned(4)})
    assert [arbiter_layout(n, pay)["index"].shape.width for n in (1, 2, 3, 4, 5, 8, 9)] == [1, 1, 2, 2, 3, 3, 4]
    assert LowestFirstArbiter(3, pay).o.payload.shape()["payload"].shape == pay
    with pytest.raises(ValueError, match="arbiter needs at least one input, got 0"):
        LowestFirstArbiter(0, pay)
