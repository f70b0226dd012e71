# amaranth: UnusedElaboratable=no
"""A camera cannot wait: the camera interface, the sensor timing, overruns, a reset in mid-frame, and the
parallel units that make 640x480 at 30 frames/s (hdl/camera.py, hdl/top.py, sim/system/)."""

import numpy as np
import pytest
from amaranth.hdl import ClockDomain, Module, Signal
from amaranth.sim import Simulator

from golden.config import DEFAULT, SiftConfig, preset
from golden.dog import cut_frame
from golden.orimag import cordic
from hdl.camera import CameraInput
from hdl.cdc import StatusSnapshot
from hdl.orimag.cordic import CordicBank
from sim.backends import RunSpec, simulate
from sim.system import compare, golden_frames, run_frames
from sim.system.camera import camera_times

from .conftest import PHOTOS, needs_verilator, photo

SMALL = SiftConfig(width=64, height=48)


def _frame_words(w, h, n_frames):
    out = []
    for k in range(n_frames):
        for y in range(h):
            for x in range(w):
                out.append({"data": (x + 3 * y + 7 * k) & 255, "first": int(x == y == 0), "eol": int(x == w - 1),
                            "last": int(x == w - 1 and y == h - 1)})
    return out


def test_camera_input_counts_and_cuts_frames():
    """The camera interface against a Python model: a refused pixel is lost, so is the rest of its frame
    (discarded, counted) until the next ``first``; the sticky flag stays; delivered pixels are a prefix."""
    w, h = 6, 4
    pix = _frame_words(w, h, 3)
    refuse = {9, 10, 30}              # cycles (pixel index + 1) in which the DoG side is not ready
    dut = CameraInput()
    sim = Simulator(dut)
    sim.add_clock(1e-6)
    got, mon = [], {}

    async def tb(ctx):
        for t in range(len(pix) + 3):
            if t < len(pix):
                ctx.set(dut.i.valid, 1)
                ctx.set(dut.i.payload, pix[t])
            else:
                ctx.set(dut.i.valid, 0)
            ctx.set(dut.o.ready, int(t not in refuse))
            await ctx.delay(1e-8)
            if ctx.get(dut.o.valid) and ctx.get(dut.o.ready):
                got.append(t - 1)             # index of the pixel delivered (one register of latency)
            if t == 12:
                mon["mid"] = {k: ctx.get(dut.monitor[k]) for k in ("overrun", "lost", "lost_frame", "frames")}
            await ctx.tick()
        mon["end"] = {k: ctx.get(dut.monitor[k]) for k in ("overrun", "lost", "lost_frame", "frames", "frames_in")}

    sim.add_testbench(tb)
    sim.run()
    # model: pixel p is offered in cycle p + 1; refused at 9 -> pixel 8 and the rest of frame 0 lost;
    # frame 1 (pixels 24..47) whole; refused at 30 -> pixel 29 lost and frame 1's rest (30..47); frame 2 whole
    n = w * h
    want = [p for p in range(3 * n) if not (8 <= p < n or 29 <= p < 2 * n)]
    assert got == want
    assert mon["mid"] == {"overrun": 1, "lost": 4, "lost_frame": 4, "frames": 1}, mon["mid"]
    assert mon["end"] == {"overrun": 1, "lost": (n - 8) + (2 * n - 29), "lost_frame": 0, "frames": 3,
                          "frames_in": 1}, mon["end"]


def test_status_snapshot_is_never_torn():
    """A 16-bit counter crosses from a fast domain into a slow one: every value seen on the far side is a
    value the counter really had (never a mix of two), the values only grow, and the last one arrives."""
    dut = StatusSnapshot(16, src_domain="a", dst_domain="b")
    m = Module()
    m.domains.a = ClockDomain("a")
    m.domains.b = ClockDomain("b")
    m.submodules.dut = dut
    cnt = Signal(16)
    run = Signal(init=1)
    with m.If(run):
        m.d.a += cnt.eq(cnt + 0x0101)          # every bit changes often: a torn read would show
    m.d.comb += dut.i.eq(cnt)
    sim = Simulator(m)
    sim.add_clock(7e-9, domain="a")
    sim.add_clock(23e-9, domain="b")
    seen = []

    async def tb(ctx):
        for k in range(400):
            if k == 300:
                ctx.set(run, 0)
            await ctx.tick("b")
            seen.append(ctx.get(dut.o))
        seen.append(ctx.get(cnt))

    sim.add_testbench(tb)
    sim.run()
    final = seen.pop()
    had = {(k * 0x0101) & 0xFFFF: k for k in range(2000)}     # every value the counter took, and when
    assert all(v in had for v in seen), "a torn (mixed) value"
    steps = [had[v] for v in seen]
    assert all(b >= a for a, b in zip(steps, steps[1:])) and len(set(steps)) > 50
    assert seen[-1] == final


@pytest.mark.parametrize("units", [1, 3])
def test_cordic_bank_keeps_order_and_values(units):
    rng = np.random.default_rng(units)
    dx, dy = rng.integers(-255, 256, 200), rng.integers(-255, 256, 200)
    dut = CordicBank(DEFAULT, units)
    res = simulate(RunSpec(dut, {"i": [{"dx": int(a), "dy": int(b)} for a, b in zip(dx, dy)]}, {"o": 200},
                           {"sync": 100e6}, backend="pysim"))
    got = res.fields("o")
    mag, ori = cordic(dx, dy, DEFAULT)
    assert np.array_equal(got["mag"], mag) and np.array_equal(got["ori"], ori)
    # throughput: `units` pixels per 21 cycles once the pipeline is full
    per = np.diff(res.transfer_cycles["o"][20:]).mean()
    assert abs(per - 21 / units) < 0.5, per


def test_sensor_schedule():
    t = camera_times(SMALL, 2, start=4)
    hb, vb = SMALL.blanking
    assert t[0] == 4 and t[63] == 4 + 63 and t[64] == 4 + 64 + hb            # h-blank after each line
    assert t[64 * 48] == 4 + SMALL.frame_clocks and len(t) == 2 * 64 * 48     # v-blank after each frame


@needs_verilator
def test_camera_ready_through_whole_frames_at_320x240():
    """Five 320x240 photographs from the OV7725's QVGA timing: the design takes every pixel (its own
    counter of refused pixels stays 0, and so does the simulator's), no FIFO overflows, RTL == golden,
    and 30 frames/s measured between frames."""
    cfg = SiftConfig()
    frames = [photo(n) for n in PHOTOS]
    run = run_frames(frames, cfg)
    assert run.stop_reason == "done"
    assert run.camera_lost == [0] * 5 and not run.camera_overrun
    assert run.fifo_overflow == [False] * 3
    assert all(c["matches_golden"] and c["intact"] for c in compare(run, golden_frames(frames, cfg, run)))
    assert abs(run.fps - 30.0) < 1e-6
    assert max(cfg.clocks.values()) <= 100e6


@needs_verilator
def test_forced_overrun_is_counted_cut_and_recovered():
    """A frame streamed without horizontal blanking is too fast for OriMag at 2.645 MHz: the camera
    interface loses pixels (sticky flag, count); that frame's features are exactly golden's for the part
    that arrived (and there are some), and the next frames, at the sensor's timing, equal golden."""
    cfg = SMALL.replace(orimag_hz=2.645e6)
    frames = [photo("brick", (64, 48)), photo("coins", (64, 48)), photo("camera", (64, 48))]
    t = camera_times(cfg, 3)
    t[:64 * 48] = t[0] + np.arange(64 * 48)
    run = run_frames(frames, cfg, times=t)
    assert run.stop_reason == "done" and run.camera_overrun
    assert 0 < run.camera_lost[0] < 64 * 48 and run.camera_lost[1:] == [0, 0]
    gold = golden_frames(frames, cfg, run)
    res = compare(run, gold)
    assert all(r["matches_golden"] for r in res), res
    assert not res[0]["intact"] and res[1]["intact"] and res[2]["intact"]
    full = golden_frames(frames[:1], cfg)[0].features
    assert 0 < len(run.features[0]) < len(full), (len(run.features[0]), len(full))
    # the cut is where the counter says: Kp received the DoG prefix of the delivered camera pixels
    cut = cut_frame(64 * 48 - run.camera_lost[0], cfg)
    assert [c["dog"] for c in cut] == run.kp_words[0]


@needs_verilator
def test_reset_in_mid_frame_through_the_synchronisers():
    """The top level's asynchronous reset, held for 20 pixel clocks in the middle of frame 0, goes
    through hdl.clocking.ClockedTop's reset synchronisers into all three domains; the frames after it
    equal golden."""
    cfg = SMALL
    frames = [photo("coffee", (64, 48)), photo("coins", (64, 48)), photo("camera", (64, 48))]
    mid = camera_times(cfg, 1)[64 * 30]
    run = run_frames(frames, cfg, reset=(int(mid), int(mid) + 20))
    assert run.stop_reason == "done"
    assert run.camera_lost[0] == 64 * 48 and run.camera_lost[1:] == [0, 0]
    res = compare(run, golden_frames(frames, cfg, run))
    assert res[1]["matches_golden"] and res[2]["matches_golden"] and res[1]["intact"], res
    assert len(run.features[1]) > 0


@needs_verilator
def test_two_kp_cores_and_cordic_banks_at_small_size():
    """kp_cores=2 and three CORDIC modules per group on a small frame: the same results as golden."""
    cfg = SMALL.replace(kp_cores=2, cordic_units=(3, 2))
    frames = [photo("coffee", (64, 48)), photo("coins", (64, 48))]
    run = run_frames(frames, cfg)
    assert all(c["matches_golden"] and c["intact"] for c in compare(run, golden_frames(frames, cfg, run)))
    assert sum(len(f) for f in run.features) > 0


@needs_verilator
def test_vga_at_30_fps_with_clocks_at_most_100_mhz():
    """640x480 from the OV7725's VGA timing (12.0 MHz pixel clock) with the vga preset's parallelism:
    30 frames/s, no camera overrun, no FIFO overflow, RTL == golden, every clock <= 100 MHz."""
    cfg = SiftConfig(**preset("vga"))
    assert max(cfg.clocks.values()) <= 100e6
    frames = [photo(n, (640, 480)) for n in PHOTOS[:2]]
    run = run_frames(frames, cfg)
    assert run.camera_lost == [0, 0] and run.fifo_overflow == [False] * 3
    assert all(c["matches_golden"] and c["intact"] for c in compare(run, golden_frames(frames, cfg, run)))
    assert abs(run.fps - 30.0) < 1e-6
