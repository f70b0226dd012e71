# amaranth: UnusedElaboratable=no
"""DoG->Kp FIFO (hdl/kp/fifo.py): exact depth, drops without back-pressure, monitors; and the whole
FIFOs + arbiter + Kp chain recovering from an overflow (two clock domains, pysim)."""

import time

import numpy as np
import pytest
from amaranth.hdl import ClockDomain, Elaboratable, Module
from amaranth.lib import data
from amaranth.sim import Simulator

from golden.config import DEFAULT, SiftConfig
from golden.dog import pyramid
from golden.kp import detect
from hdl.kp import KpBlock
from hdl.kp.fifo import KpFifo
from tests.conftest import photo
from tests.test_hdl_kp import FIELDS, dog_words, interleave, sort_golden, to_features

MON = ("level", "max_level", "max_level_total", "overflow", "dropped", "frames", "written")
#: frame B's maximum level in test_exact_depth_drop_and_resync (the estimate's synchroniser latency at
#: these clock ratios; pinned so that a change in the estimate shows)
B_MAX_LEVEL = 4


def word(k, first=0):
    return {"data": [k % 32, (k // 32) % 32, 1, 2, 3], "first": first, "eol": 0, "last": 0}


class FifoTop(Elaboratable):
    def __init__(self, dut):
        self.dut = dut

    def elaborate(self, platform):
        m = Module()
        m.domains.pixel = ClockDomain()
        m.domains.kp = ClockDomain()
        m.submodules.dut = self.dut
        return m


def test_exact_depth_drop_and_resync():
    """Depth 5 (AsyncFIFO rounds to 8): a burst keeps exactly 5, drops the rest of the frame, counts,
    and the next frame's ``first`` gets through once there is room."""
    dut = KpFifo(DEFAULT, 5)
    sim = Simulator(FifoTop(dut))
    sim.add_clock(1e-8, domain="pixel")
    sim.add_clock(0.3e-8, domain="kp")
    got = []
    res = {}

    async def writer(ctx):
        assert ctx.get(dut.i.ready) == 1
        for k in range(12):                       # frame A: 12 words, nobody reads
            ctx.set(dut.i.payload, word(k, first=int(k == 0)))
            ctx.set(dut.i.valid, 1)
            await ctx.tick("pixel")
        ctx.set(dut.i.valid, 0)
        for _ in range(4):
            await ctx.tick("pixel")
        res["a"] = {k: ctx.get(dut.monitor[k]) for k in MON}
        res["release"] = True
        for _ in range(40):                       # the reader drains while frame A's rest would come
            await ctx.tick("pixel")
        for k in range(3):                        # more words of frame A: still discarded
            ctx.set(dut.i.payload, word(100 + k))
            ctx.set(dut.i.valid, 1)
            await ctx.tick("pixel")
        for k in range(4):                        # frame B
            ctx.set(dut.i.payload, word(200 + k, first=int(k == 0)))
            ctx.set(dut.i.valid, 1)
            await ctx.tick("pixel")
        ctx.set(dut.i.valid, 0)
        for _ in range(30):
            await ctx.tick("pixel")
        res["b"] = {k: ctx.get(dut.monitor[k]) for k in MON}

    async def reader(ctx):
        while not res.get("release"):
            await ctx.tick("kp")
        ctx.set(dut.o.ready, 1)
        while len(got) < 9:
            valid, payload = await ctx.tick("kp").sample(dut.o.valid, dut.o.payload).until(dut.o.valid)
            got.append((int(payload.data[0]) + 32 * int(payload.data[1]), int(payload.first)))

    sim.add_testbench(writer)
    sim.add_testbench(reader)
    sim.run()
    a, b = res["a"], res["b"]
    # frame A: 5 of its 12 words written (the prefix Kp gets), 7 dropped; one frame start offered
    assert a == {"level": 5, "max_level": 5, "max_level_total": 5, "overflow": 1, "dropped": 7,
                 "frames": 1, "written": 5}, a
    assert got == [(0, 1), (1, 0), (2, 0), (3, 0), (4, 0), (200, 1), (201, 0), (202, 0), (203, 0)], got
    # frame B: all 4 words written; its maximum restarts with it (1 at its first word, then each write
    # counts until the reads come back through the synchroniser, 3-4 write cycles later: at most 4)
    assert b["overflow"] == 1 and b["dropped"] == 10 and b["level"] == 0, b
    assert b["frames"] == 2 and b["written"] == 4 and b["max_level_total"] == 5, b
    assert 1 <= b["max_level"] <= 4 and b["max_level"] == B_MAX_LEVEL, b


def test_overflow_then_clean_frame():
    """Depths 2/2/2, frame 1 at one word per 12 Kp cycles, never waiting: the FIFOs overflow
    (flags, drop counts, a max level of 2); frame 1's features are a subset of golden's (a delivered
    frame is a prefix); frame 2 -- written only while a FIFO reports room -- equals golden exactly."""
    cfg = SiftConfig(width=32, height=28, kp_border=3, fifo_depths=(2, 2, 2))
    img1, img2 = photo("coffee", (32, 28)), photo("camera", (32, 28))
    dogs1, dogs2 = pyramid(img1, cfg)[1], pyramid(img2, cfg)[1]
    gold1, gold2 = detect(dogs1, cfg)[0], detect(dogs2, cfg)[0]
    words1 = interleave([dog_words(d, o) for o, d in enumerate(dogs1)], 3)
    words2 = interleave([dog_words(d, o) for o, d in enumerate(dogs2)], 4)
    blk = KpBlock(cfg)
    sim = Simulator(FifoTop(blk))
    # Frame 1 brings one word per 4 pixel clocks (the FIFO's level estimate sees a read ~3-4 pixel
    # clocks late, so a 2-word FIFO cannot take words faster) = 12 Kp cycles: a non-candidate word (10)
    # keeps up, a candidate word (>= 23) does not.
    sim.add_clock(3e-8, domain="pixel")
    sim.add_clock(1e-8, domain="kp")
    phase = {"n": 1, "done": False}
    feats = {1: [], 2: []}
    mon = {}
    names = list(blk.o.payload.feature.shape().members.keys())
    depth = cfg.fifo_depths

    def busy(ctx):
        return (any(ctx.get(blk.fifo[o].level) for o in range(cfg.octaves)) or ctx.get(blk.busy)
                or ctx.get(blk.o.valid))

    def monitors(ctx, names):
        return [{k: ctx.get(blk.fifo[o][k]) for k in names} for o in range(cfg.octaves)]

    async def source(ctx):
        for w in words1:                  # one word per pixel clock, no waiting: overflows
            port = blk.i[w["index"]]
            assert ctx.get(port.ready)
            ctx.set(port.payload, w["payload"])
            ctx.set(port.valid, 1)
            await ctx.tick("pixel")
            ctx.set(port.valid, 0)
            for _ in range(3):
                await ctx.tick("pixel")
        # vertical blanking: wait until every FIFO is empty and Kp idle
        while busy(ctx):
            await ctx.tick("pixel")
        for _ in range(4):
            await ctx.tick("pixel")
        mon[1] = monitors(ctx, ("overflow", "dropped", "max_level_total"))
        phase["n"] = 2
        for w in words2:                  # a camera that waits while the FIFO reports no room
            o = w["index"]
            while ctx.get(blk.fifo[o].level) >= depth[o]:
                await ctx.tick("pixel")
            ctx.set(blk.i[o].payload, w["payload"])
            ctx.set(blk.i[o].valid, 1)
            await ctx.tick("pixel")
            ctx.set(blk.i[o].valid, 0)
        while busy(ctx):
            await ctx.tick("pixel")
        for _ in range(4):
            await ctx.tick("pixel")
        mon[2] = monitors(ctx, ("overflow", "dropped", "max_level"))
        phase["done"] = True

    async def sink(ctx):
        ctx.set(blk.o.ready, 1)
        while not phase["done"]:
            _, _, valid, payload = await ctx.tick("kp").sample(blk.o.valid, blk.o.payload)
            if valid:
                feats[phase["n"]].append({k: int(payload.feature[k]) for k in names})

    t = time.time()
    sim.add_testbench(source)
    sim.add_testbench(sink, background=True)
    sim.run()
    print(f"\nmonitors after frame 1 {mon[1]}, after frame 2 {mon[2]}; frame 1: {len(feats[1])} of "
          f"{len(gold1)} golden features, frame 2: {len(feats[2])}; {time.time() - t:.1f} s")
    # Octave 0 (the busiest, though served first) overflows and discards the rest of its frame, which
    # leaves the Kp time for the others.
    assert mon[1][0]["overflow"] and mon[1][0]["dropped"] > 0 and mon[1][0]["max_level_total"] == 2, mon[1]
    assert all((m["dropped"] > 0) == bool(m["overflow"]) for m in mon[1]), mon[1]
    # Frame 2 dropped nothing more, and it matches golden exactly.
    assert [m["dropped"] for m in mon[2]] == [m["dropped"] for m in mon[1]]
    assert np.array_equal(to_features(feats[2]), sort_golden(gold2))
    assert len(gold2) > 0
    g1 = {tuple(int(r[k]) for k in FIELDS) for r in gold1}
    assert all(tuple(f[k] for k in FIELDS) in g1 for f in feats[1])
    assert 0 < len(feats[1]) < len(gold1)


def _burst(dut, words, reads=False, ticks=20, read_after=0):
    """Offer ``words`` (payload dicts; ``None``: a pixel clock with nothing) one per pixel clock, then
    idle; return the monitor and what the read side delivered (``reads``: a reader ready after
    ``read_after`` Kp clocks)."""
    sim = Simulator(FifoTop(dut))
    sim.add_clock(1e-8, domain="pixel")
    sim.add_clock(0.3e-8, domain="kp")
    got, res = [], {}

    async def writer(ctx):
        for w in words:
            if w is not None:
                ctx.set(dut.i.payload, w)
            ctx.set(dut.i.valid, int(w is not None))
            await ctx.tick("pixel")
        ctx.set(dut.i.valid, 0)
        for _ in range(ticks):
            await ctx.tick("pixel")
        res["mon"] = {k: ctx.get(dut.monitor[k]) for k in MON}

    async def reader(ctx):
        for _ in range(read_after):
            await ctx.tick("kp")
        ctx.set(dut.o.ready, int(reads))
        while True:
            _, _, valid, payload = await ctx.tick("kp").sample(dut.o.valid, dut.o.payload)
            if valid and reads:
                got.append(payload)

    sim.add_testbench(writer)
    sim.add_testbench(reader, background=True)
    sim.run()
    return res["mon"], got


def test_depth_one_and_its_monitors():
    """The smallest FIFO: one word kept, the rest of the frame dropped and counted; a second frame start
    is counted even when it finds no room (and is dropped with its frame)."""
    dut = KpFifo(DEFAULT, 1)
    mon, _ = _burst(dut, [word(0, 1), word(1), word(2), word(3, 1), word(4)])
    assert mon == {"level": 1, "max_level": 1, "max_level_total": 1, "overflow": 1, "dropped": 4,
                   "frames": 2, "written": 0}, mon


def test_frame_whose_first_word_found_no_room_is_dropped_whole():
    """Frame A overflows a 2-word FIFO; frame B's ``first`` word arrives while it is still full and is
    dropped, so the rest of B is dropped too even after the reader has made room (a frame reaches Kp from
    its ``first`` word or not at all); B's start does not restart the frame's maximum."""
    dut = KpFifo(DEFAULT, 2)
    words = [word(0, 1), word(1), word(2), word(10, 1)] + [None] * 30 + [word(11), word(12)]
    mon, got = _burst(dut, words, reads=True, read_after=12)
    assert [(int(p.data[0]), int(p.first)) for p in got] == [(0, 1), (1, 0)]
    assert mon == {"level": 0, "max_level": 2, "max_level_total": 2, "overflow": 1, "dropped": 4,
                   "frames": 2, "written": 0}, mon


def test_one_word_frame_max_level_and_widths():
    """A frame of one word into an empty FIFO peaks at exactly 1; the monitor's fields are as wide as
    the status readout expects (level up to the depth, a 32-bit drop count since reset by default, and
    a per-frame count that holds a whole 320x240 frame: 17 bits)."""
    dut = KpFifo(DEFAULT, 127)
    assert len(dut.monitor.level) == 7 and len(dut.monitor.max_level) == 7 and len(dut.monitor.dropped) == 32
    assert len(dut.monitor.dropped_frame) == 17
    assert len(KpFifo(DEFAULT, 5, count_bits=6).monitor.dropped) == 6
    mon, got = _burst(dut, [word(5, 1)], reads=True)
    assert len(got) == 1 and mon["max_level"] == 1 and mon["level"] == 0 and mon["written"] == 1, mon


def test_other_payload_layout_passes_through():
    """``layout=``: any payload with a ``first`` bit is carried unchanged (here 12 data bits)."""
    lay = data.StructLayout({"data": 12, "first": 1})
    dut = KpFifo(DEFAULT, 8, layout=lay)
    assert dut.i.payload.shape() == lay and dut.o.payload.shape() == lay
    words = [{"data": 4095 - 17 * k, "first": int(k == 0)} for k in range(6)]
    mon, got = _burst(dut, words, reads=True)
    assert [(int(p.data), int(p.first)) for p in got] == [(w["data"], w["first"]) for w in words]
    assert mon["written"] == 6 and mon["frames"] == 1 and mon["dropped"] == 0 and not mon["overflow"]


def test_bad_depth():
    with pytest.raises(ValueError, match="FIFO depth must be >= 1, got 0"):
        KpFifo(DEFAULT, 0)
