# amaranth: UnusedElaboratable=no
"""hdl.dog.gauss.GaussianFilter and hdl.dog.DoGBlock against golden.dog (IV-C1, Fig. 4, Fig. 6), bit for bit,
under pysim, through the one test shape of sim.pysim.run_streams."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.hdl import ResetInserter, Shape, Signal, unsigned
from amaranth.sim import Simulator
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from golden.config import DEFAULT, SiftConfig, preset
from golden.dog import decimate, dog, gaussian, gaussian_fine, pyramid
from hdl.dog import Decimator, DoGBlock
from hdl.dog.cascade import Subtractor, fine_bits
from hdl.dog.gauss import GaussianFilter, check_kernel, gauss_layout
from hdl.layouts import dog_shape
from sim.backends.pysim import run_streams
from sim.frames import frame_payloads, payloads_to_image

from .conftest import photo, take_held_output
from .strategies import frames
from .verilog_text import memory_bits

W, H = 48, 32                      # smallest even size whose third octave (12x8) still fits a 7x7 kernel
CFG = DEFAULT.replace(width=W, height=H)
#: The paper's arithmetic: 8-bit rows, DoG = difference of 8-bit pixels, 5 bits unsigned.
CFG_PAPER = CFG.replace(**preset("paper"))
PAPER = DEFAULT.replace(**preset("paper"))
FW, FH = 20, 14                    # single-filter frames


def coffee(w=W, h=H):
    return photo("coffee", (w, h))


def make_image(kind: int, seed: int, w: int, h: int) -> np.ndarray:
    """Random test images that also reach the clamps and the DoG saturation."""
    rng = np.random.default_rng(seed)
    if kind == 0:
        return rng.integers(0, 256, (h, w), dtype=np.uint8)
    if kind == 1:                           # black/white blobs: large DoG of both signs
        return (rng.integers(0, 2, (h, w)) * 255).astype(np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]             # smooth ramp + noise, saturating at both ends
    return np.clip(xx * 300 // w - 20 + rng.integers(-8, 9, (h, w)), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------------------
# GaussianFilter

def _cycle_budget(cycles: int, kw) -> int:
    """Four times the cycles a run needs when nothing waits, stretched by the source's gaps and the
    sink's stalls, plus a margin: a design that stops delivering (a mutant that never ends a frame)
    fails in seconds instead of running to run_streams' 10 million cycles."""
    slow = (1 - kw.get("gap", 0.0)) * (1 - kw.get("stall", 0.0))
    return int(4 * cycles / max(slow, 0.05)) + 10_000


def run_filter(kernel, frames, *, sideband=None, sides=None, cfg=DEFAULT, **kw):
    h, w = frames[0].shape
    dut = GaussianFilter(cfg, kernel, w, h, sideband=sideband)
    items = []
    for f, img in enumerate(frames):
        pl = frame_payloads(img)
        if sides is not None:
            for p, s in zip(pl, sides[f].ravel()):
                p["side"] = int(s)
        items += pl
    kw.setdefault("max_cycles", _cycle_budget(len(items) + 4 * w + 16, kw))
    got, cycles = run_streams(dut, {dut.i: items}, {"o": (dut.o, w * h * len(frames))}, **kw)
    outs = [got["o"][k * w * h:(k + 1) * w * h] for k in range(len(frames))]
    return dut, outs, cycles


@pytest.mark.parametrize("octave,scale", [(o, s) for o in range(DEFAULT.octaves) for s in range(DEFAULT.scales)])
def test_filter_matches_golden(octave, scale):
    """(a) every config kernel, incl. borders; two frames back to back, the second reaching the clamp;
    the 8-bit pixel and the fine (8 + dog_frac_bits + dog_round_bits)-bit column result from 12-bit rows,
    as golden ``gaussian_fine``."""
    k = DEFAULT.kernels[octave][scale]
    a = make_image(0, 10 * octave + scale, FW, FH)
    b = make_image(1, 10 * octave + scale, FW, FH)
    b[:, :FW // 2] = 255                     # a flat 255 area: acc*mult rounds up to the clamp
    dut, outs, _ = run_filter(k, [a, b])
    for img, out in zip((a, b), outs):
        g, f = gaussian_fine(img, k, DEFAULT)
        assert np.array_equal(payloads_to_image(out, FW, FH), g)
        assert np.array_equal(payloads_to_image(out, FW, FH, "fine"), f)
        assert np.array_equal(g, gaussian(img, k, DEFAULT))


@pytest.mark.parametrize("row,frac,rnd", [(0, 0, 0), (0, 2, 0), (0, 1, 1), (2, 3, 0), (8, 4, 8), (3, 0, 0), (4, 2, 0)])
def test_filter_fine_widths(row, frac, rnd):
    """Other row and fine widths (fine 0 = no ``fine`` member: the DoG uses the 8-bit pixel), clamp
    included; rows narrower, as wide and wider than the fine output."""
    cfg = DEFAULT.replace(row_frac_bits=row, dog_frac_bits=frac, dog_round_bits=rnd)
    frac = frac + rnd
    k = cfg.kernels[0][4]
    img = make_image(1, 40 + frac + row, FW, FH)
    img[:, :FW // 2] = 255
    dut, outs, _ = run_filter(k, [img], cfg=cfg)
    g, f = gaussian_fine(img, k, cfg)
    assert np.array_equal(payloads_to_image(outs[0], FW, FH), g)
    if frac:
        assert f.max() == 255 << frac
        assert np.array_equal(payloads_to_image(outs[0], FW, FH, "fine"), f)
    else:
        assert "fine" not in dut.o.payload.shape().members and np.array_equal(f, g)


@pytest.mark.parametrize("kernel", [(0, 0, 6, 1, 6, 0, 0), (1, 1, 3, 1, 3, 1, 1)])
def test_filter_clamps_the_overshoot(kernel):
    """With the widest fractions (12-bit row fraction 8, fine 12) the multiply-and-shift ÷N of these
    kernels overshoots 255 grey levels on a white window (by 4 and 10 fine LSBs, 1 row LSB): the clamp
    is live and the RTL clamps exactly where golden does."""
    cfg = DEFAULT.replace(row_frac_bits=8, dog_frac_bits=4, dog_round_bits=8)
    img = make_image(1, 11, FW, FH)
    img[:FH // 2] = 255
    dut, outs, _ = run_filter(kernel, [img], cfg=cfg)
    g, f = gaussian_fine(img, kernel, cfg)
    assert f.max() == 255 << 12                      # clamped, not 255 << 12 plus the overshoot
    assert np.array_equal(payloads_to_image(outs[0], FW, FH, "fine"), f)
    assert np.array_equal(payloads_to_image(outs[0], FW, FH), g)


def test_filter_stream_layouts():
    """The filter's ports carry the paper's 8-bit Gaussian pixel and one-bit frame markers (what the
    subtractors, the decimator and OriMag connect to); ``fine`` and ``side`` appear only when asked for."""
    plain = {"data": unsigned(8), "first": unsigned(1), "eol": unsigned(1), "last": unsigned(1)}
    def widths(layout):
        return {k: Shape.cast(f.shape) for k, f in layout}
    assert widths(gauss_layout()) == plain
    assert widths(gauss_layout(unsigned(5))) == {**plain, "side": unsigned(5)}
    assert widths(gauss_layout(None, 7)) == {**plain, "fine": unsigned(15)}
    k = DEFAULT.kernels[0][1]
    dut = GaussianFilter(DEFAULT.replace(dog_frac_bits=0, dog_round_bits=0), k, FW, FH)
    assert widths(dut.i.payload.shape()) == plain and widths(dut.o.payload.shape()) == plain


@pytest.mark.parametrize("kernel,side,row_frac,mults,lbs", [
    ((1, 2, 4, 5, 4, 2, 1), None, 4, 6, 6),          # an inner tap of 2 needs its multiplier
    ((0, 1, 40, 144, 40, 1, 0), 13, 4, 4, 5),        # a tap of 1 needs none; zero end taps: 5 buffers
    ((0, 0, 2, 13, 2, 0, 0), 22, 0, 4, 4),           # two zero taps each side: 4 buffers (3 minimum)
])
def test_filter_structure(kernel, side, row_frac, mults, lbs):
    """The documented multipliers, line buffers and memory bits (equal to the memories of the
    elaborated filter, sideband-widened rows included), a one-bit busy, the sideband kept."""
    sb = None if side is None else unsigned(side)
    dut = GaussianFilter(DEFAULT, kernel, FW, FH, sideband=sb, row_frac=row_frac)
    assert (dut.multipliers, dut.line_buffers) == (mults, lbs) and len(dut.busy) == 1
    assert dut.sideband is sb
    assert dut.memory_bits == FW * (lbs * (8 + row_frac) + 3 * (side or 0))
    assert memory_bits(verilog.convert(dut, name="g")) == dut.memory_bits


def test_filter_parameter_bounds():
    """Kernel taps up to the configuration's ``coef_max`` (255 by default), fraction widths 0..16 as
    integers; anything else is refused with its reason."""
    k = DEFAULT.kernels[0][0]                       # 0 1 40 144 40 1 0
    assert check_kernel((0, 1, 2, 255, 2, 1, 0)) == (0, 1, 2, 255, 2, 1, 0)
    with pytest.raises(ValueError, match=r"taps must be in 0\.\.255 "):
        check_kernel((0, 1, 2, 256, 2, 1, 0))
    cfg = SiftConfig(width=W, height=H)
    object.__setattr__(cfg, "coef_max", 100)
    with pytest.raises(ValueError, match=r"taps must be in 0\.\.100 "):
        GaussianFilter(cfg, k, FW, FH)
    for name in ("fine", "row_frac"):
        assert getattr(GaussianFilter(DEFAULT, k, FW, FH, **{name: 16}), name) == 16
        for bad in (17, -1, 2.0, True):
            with pytest.raises(ValueError, match=rf"^{name} must be an integer in 0\.\.16, got {bad!r}$"):
                GaussianFilter(DEFAULT, k, FW, FH, **{name: bad})


def test_filter_sideband_gaps_stalls_odd_size():
    """The sideband leaves with the output pixel of the same (x, y); gaps and stalls change nothing."""
    w, h = 9, 7                               # odd, and the smallest legal height
    k = DEFAULT.kernels[0][3]
    rng = np.random.default_rng(3)
    frames = [make_image(0, 5, w, h), make_image(2, 6, w, h)]
    sides = [rng.integers(0, 1 << 13, (h, w)) for _ in frames]
    for gap, stall in ((0.0, 0.0), (0.4, 0.5)):
        _, outs, _ = run_filter(k, frames, sideband=unsigned(13), sides=sides, gap=gap, stall=stall, seed=7)
        for img, side, out in zip(frames, sides, outs):
            assert np.array_equal(payloads_to_image(out, w, h), gaussian(img, k, DEFAULT))
            assert np.array_equal(payloads_to_image(out, w, h, "side"), side)


def test_filter_timing():
    """(f) lag 3w+11; one frame = w*h + lag cycles, also the period of back-to-back frames; resources."""
    k = DEFAULT.kernels[0][0]
    dut1, _, one = run_filter(k, [make_image(0, 1, FW, FH)])
    _, _, three = run_filter(k, [make_image(0, 1, FW, FH)] * 3)
    lag = 3 * FW + 11
    assert dut1.lag == lag and dut1.latency == lag + 1 and dut1.cycles_per_frame == FW * FH + lag
    # run_streams counts up to and including the cycle of the last output transfer.
    assert one == FW * FH + lag + 1
    assert three == 3 * (FW * FH + lag) + 1
    # Resources as documented: 3 coefficient multipliers per pass at most, 6 line buffers of 8 + 4 bits.
    assert dut1.multipliers == 4                       # (0, 1, 40, 144, 40, 1, 0): taps 40 and 144
    other = GaussianFilter(DEFAULT, DEFAULT.kernels[0][3], FW, FH)    # (1, 14, 68, 115, 68, 14, 1)
    assert other.multipliers == 6
    # Line buffers: 6 of 12 bits (8 with the paper's rows), minus those of rows that only zero end taps
    # would multiply.
    assert other.line_buffers == 6 and other.memory_bits == 6 * 12 * FW
    assert GaussianFilter(PAPER, DEFAULT.kernels[0][3], FW, FH).memory_bits == 6 * 8 * FW
    assert dut1.line_buffers == 5 and dut1.memory_bits == 5 * 12 * FW
    narrow = GaussianFilter(DEFAULT, DEFAULT.kernels[1][0], FW, FH)           # 0 0 2 13 2 0 0
    assert narrow.line_buffers == 4
    side = GaussianFilter(DEFAULT, k, FW, FH, sideband=unsigned(5))
    assert side.memory_bits == FW * (60 + 3 * 5)                           # sideband in lb0..lb2


@pytest.mark.parametrize("pace", [2, 3, 4])
def test_filter_flush_pace(pace):
    """``flush_pace`` p (octave o of the DoG block uses 2**o): the flush takes one step per p cycles, so
    the last output leaves ``(lag - 1) * p + 2`` cycles after the last input; the image is unchanged, and
    a second frame right behind it too."""
    k = DEFAULT.kernels[1][2]
    frames = [make_image(0, 8, FW, FH), make_image(2, 9, FW, FH)]
    dut = GaussianFilter(DEFAULT, k, FW, FH, flush_pace=pace)
    got, cycles = run_streams(dut, {dut.i: frame_payloads(frames[0])}, {"o": (dut.o, FW * FH)})
    assert cycles == FW * FH + (dut.lag - 1) * pace + 2, (cycles, dut.lag)
    assert np.array_equal(payloads_to_image(got["o"], FW, FH), gaussian(frames[0], k, DEFAULT))
    dut2 = GaussianFilter(DEFAULT, k, FW, FH, flush_pace=pace)
    items = frame_payloads(frames[0]) + frame_payloads(frames[1])
    got2, _ = run_streams(dut2, {dut2.i: items}, {"o": (dut2.o, 2 * FW * FH)})
    for n, img in enumerate(frames):
        out = got2["o"][n * FW * FH:(n + 1) * FW * FH]
        assert np.array_equal(payloads_to_image(out, FW, FH), gaussian(img, k, DEFAULT)), n
    with pytest.raises(ValueError, match="flush_pace must be an integer >= 1, got 0"):
        GaussianFilter(DEFAULT, k, FW, FH, flush_pace=0)
    for name in ("fine", "row_frac"):
        for bad in (17, -1):
            with pytest.raises(ValueError, match=f"{name} must be an integer in 0..16, got {bad}"):
                GaussianFilter(DEFAULT, k, FW, FH, **{name: bad})


def test_filter_busy_while_its_last_output_waits():
    """``busy`` (the simulation's idle test) stays 1 while the frame's last output waits on ``o`` for a
    sink that stopped taking, and falls once it is taken."""
    k = DEFAULT.kernels[0][1]
    w, h = 9, 7
    img = make_image(0, 4, w, h)
    dut = GaussianFilter(DEFAULT, k, w, h)
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    seen = {}

    async def src(ctx):
        for p in frame_payloads(img):
            ctx.set(dut.i.payload, p)
            ctx.set(dut.i.valid, 1)
            await ctx.tick().until(dut.i.ready)
        ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        taken = 0
        ctx.set(dut.o.ready, 1)
        while taken < w * h - 1:
            _, _, valid = await ctx.tick().sample(dut.o.valid)
            taken += valid
        ctx.set(dut.o.ready, 0)                 # the last output is not taken
        await ctx.tick().until(dut.o.valid)
        for _ in range(5):
            await ctx.tick()
        seen["waiting"] = (ctx.get(dut.o.valid), ctx.get(dut.busy))
        seen["after"] = await take_held_output(ctx, dut)

    sim.add_testbench(src)
    sim.add_testbench(sink)
    sim.run()
    assert seen["waiting"] == (1, 1) and seen["after"] == (0, 0), seen


def test_filter_latency_first_output():
    """(f) at full rate the first output leaves lag + 1 cycles after the first input."""
    k = DEFAULT.kernels[0][2]
    img = make_image(0, 2, FW, FH)
    dut = GaussianFilter(DEFAULT, k, FW, FH)
    seen = {}

    def watch(ctx):
        seen["n"] = seen.get("n", 0) + 1
        if "first_out" not in seen and ctx.get(dut.o.valid) and ctx.get(dut.o.ready):
            seen["first_out"] = seen["n"]

    run_streams(dut, {dut.i: frame_payloads(img)}, {"o": (dut.o, FW * FH)}, on_cycle=watch)
    # Input 0 transfers in cycle 0; the n-th call of watch() sees the signals of cycle n.
    assert seen["first_out"] == dut.latency


def _run_reset(dut, rst, in_port, items, reset_at, outputs):
    """Dense source, always-ready sinks; ``rst`` high for the cycle in which input item ``reset_at`` is
    offered (that item is lost). Returns what the sinks collected *after* the reset."""
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    got = {n: [] for n in outputs}
    names = {n: list(p.payload.shape().members.keys()) for n, (p, _) in outputs.items()}

    async def tb(ctx):
        k, was_reset = 0, False
        for port, _ in outputs.values():
            ctx.set(port.ready, 1)
        while not all(len(got[n]) >= c for n, (_, c) in outputs.items()):
            in_reset = k == reset_at and not was_reset
            ctx.set(in_port.payload, items[min(k, len(items) - 1)])
            ctx.set(in_port.valid, int(k < len(items)))
            ctx.set(rst, int(in_reset))
            taken = ctx.get(in_port.ready) and k < len(items)
            outs = [(ctx.get(p.valid), ctx.get(p.payload)) for p, _ in outputs.values()]
            await ctx.tick()
            if in_reset:
                was_reset = True
                k += 1
                for lst in got.values():
                    lst.clear()
                continue
            k += int(bool(taken))
            for n, (valid, payload) in zip(outputs, outs):
                if valid:
                    got[n].append({f: payload[f] for f in names[n]})

    sim.add_testbench(tb)
    sim.run()
    return got


def test_filter_reset_mid_frame():
    """(d) a reset in mid-frame (outputs already flowing), then a full frame: the golden result."""
    k = DEFAULT.kernels[0][4]
    a, b = make_image(0, 8, FW, FH), make_image(2, 9, FW, FH)
    dut = GaussianFilter(DEFAULT, k, FW, FH)
    rst = Signal()
    top = ResetInserter(rst)(dut)
    items = frame_payloads(a)[:FW * 9 + 5] + frame_payloads(b)
    got = _run_reset(top, rst, dut.i, items, FW * 6, {"o": (dut.o, FW * FH)})
    assert np.array_equal(payloads_to_image(got["o"], FW, FH), gaussian(b, k, DEFAULT))


def test_filter_first_mid_frame_restarts():
    """A `first` in mid-frame (no reset) restarts the frame; the outputs whose window was complete come
    out first, as the golden result of the partial frame."""
    k = DEFAULT.kernels[0][3]
    a, b = make_image(0, 11, FW, FH), make_image(1, 12, FW, FH)
    n = FW * 8 + 7                           # pixels of frame a fed before frame b starts
    old = n - (3 * FW + 3)                   # old outputs whose 7x7 window had been taken
    dut = GaussianFilter(DEFAULT, k, FW, FH)
    got, _ = run_streams(dut, {dut.i: frame_payloads(a)[:n] + frame_payloads(b)},
                         {"o": (dut.o, old + FW * FH)}, gap=0.2, stall=0.2, seed=3)
    ref_a = gaussian(a, k, DEFAULT).ravel()[:old]
    assert [p["data"] for p in got["o"][:old]] == list(ref_a)
    assert np.array_equal(payloads_to_image(got["o"][old:], FW, FH), gaussian(b, k, DEFAULT))


# ------------------------------------------------------------------------------------------------
# DoGBlock

def dog_outputs(cfg, dut, n_frames=1):
    outs = {}
    for o in range(cfg.octaves):
        w, h = cfg.octave_size(o)
        outs[f"dog{o}"] = (dut.dog[o], w * h * n_frames)
        outs[f"gauss{o}"] = (dut.gauss[o], w * h * n_frames)
    return outs


def split_frames(cfg, got, n_frames):
    """Per frame, per octave: (gauss image, DoG stack) from the collected payloads."""
    res = []
    for f in range(n_frames):
        per = []
        for o in range(cfg.octaves):
            w, h = cfg.octave_size(o)
            sl = slice(f * w * h, (f + 1) * w * h)
            g = payloads_to_image(got[f"gauss{o}"][sl], w, h)
            ds = np.stack([payloads_to_image([dict(p, data=int(p["data"][s])) for p in got[f"dog{o}"][sl]], w, h)
                           for s in range(cfg.dog_count)])
            per.append((g, ds))
        res.append(per)
    return res


def run_dog(cfg, frames, **kw):
    dut = DoGBlock(cfg)
    items = [p for img in frames for p in frame_payloads(img)]
    kw.setdefault("max_cycles", _cycle_budget(len(frames) * dut.frame_done_cycles, kw))
    got, cycles = run_streams(dut, {dut.i: items}, dog_outputs(cfg, dut, len(frames)), **kw)
    return dut, split_frames(cfg, got, len(frames)), cycles


def assert_golden(cfg, img, per):
    gs, ds = pyramid(img, cfg)
    for o, (g, d) in enumerate(per):
        assert np.array_equal(g, gs[o][cfg.orimag_scale]), f"gauss octave {o}"
        for s in range(cfg.dog_count):
            assert np.array_equal(d[s], ds[o][s]), f"DoG octave {o} scale {s}"


@pytest.fixture(scope="module")
def coffee_dense():
    img = coffee()
    return img, run_dog(CFG, [img])


def test_dog_block_coffee(coffee_dense):
    """(b) every DoG image and every gauss output of every octave == golden pyramid, on a photograph."""
    img, (_, per, _) = coffee_dense
    assert_golden(CFG, img, per[0])
    assert per[0][0][1].max() > 0                # the photograph does exercise the DoG


@pytest.mark.parametrize("row,frac,rnd", [(0, 0, 0), (0, 2, 0), (2, 1, 2)])
def test_dog_block_other_dog_lsb(row, frac, rnd):
    """Other DoG formats: LSB 1 grey level from 8-bit rows (subtractors on the 8-bit pixels, no fine
    output), 1/4 without rounding once, 1/2 rounded once from 2 more bits and 10-bit rows."""
    cfg = CFG.replace(row_frac_bits=row, dog_frac_bits=frac, dog_round_bits=rnd)
    img = coffee()
    dut, per, _ = run_dog(cfg, [img])
    assert_golden(cfg, img, per[0])
    assert per[0][0][1].max() > 0 and per[0][0][1].min() < 0
    side = dut.filters[0][1].sideband.members["g"]
    assert side.width == 8 + frac + rnd             # F(s-1) rides the sideband at the fine width


def test_dog_block_coffee_paper():
    """(b) the paper's arithmetic (``--preset paper``): 8-bit rows and pixels, 5-bit unsigned DoG."""
    img = coffee()
    _, per, _ = run_dog(CFG_PAPER, [img])
    assert_golden(CFG_PAPER, img, per[0])
    assert per[0][0][1].min() == 0 and per[0][0][1].max() > 0


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(img=frames(max_side=40), paper=st.booleans())
def test_dog_block_random(img, paper):
    """(b) property: the DoG block == golden on a drawn frame (sizes down to the three-octave minimum of
    25x25, odd ones included; flat, saturated, checkerboard, noise or ramp content), every DoG and OriMag
    image of every octave, borders included, with the default arithmetic or the paper's."""
    h, w = img.shape
    cfg = (CFG_PAPER if paper else CFG).replace(width=w, height=h)
    _, per, _ = run_dog(cfg, [img])
    assert_golden(cfg, img, per[0])


def test_dog_block_back_to_back_and_timing(coffee_dense):
    """(c) two frames back to back == two separate golden runs; (f) one frame takes frame_done_cycles,
    each further frame frame_cycles = w*h + 3w + 11."""
    img_a, (dut1, _, one) = coffee_dense
    img_b = make_image(1, 4, W, H)
    dut, per, two = run_dog(CFG, [img_a, img_b])
    assert_golden(CFG, img_a, per[0])
    assert_golden(CFG, img_b, per[1])
    assert one == dut1.frame_done_cycles
    assert two - one == dut.frame_cycles == W * H + 3 * W + 11


def test_dog_block_reset_mid_frame():
    """(d) reset in the middle of a frame, with outputs of octave 0 already flowing, then a full frame."""
    img_a, img_b = make_image(1, 21, W, H), coffee()
    dut = DoGBlock(CFG)
    rst = Signal()
    top = ResetInserter(rst)(dut)
    items = frame_payloads(img_a)[:W * 20 + 3] + frame_payloads(img_b)
    got = _run_reset(top, rst, dut.i, items, W * 20, dog_outputs(CFG, dut))
    assert_golden(CFG, img_b, split_frames(CFG, got, 1)[0])


def test_dog_block_gaps_and_stalls(coffee_dense):
    """(e) random input gaps and output stalls on every output: same result as dense."""
    img, (_, dense, _) = coffee_dense
    _, per, _ = run_dog(CFG, [img], gap=0.3, stall=0.3, seed=5)
    for (g0, d0), (g1, d1) in zip(dense[0], per[0]):
        assert np.array_equal(g0, g1) and np.array_equal(d0, d1)


def test_dog_block_odd_sizes_other_scales():
    """Odd octave sizes (51x29 -> 26x15 -> 13x8), seed_scale 1 and orimag_scale 5 (the last filter's
    output forked to dog and gauss); the schedule formula holds there too."""
    cfg = DEFAULT.replace(width=51, height=29, seed_scale=1, orimag_scale=5)
    img = make_image(2, 3, 51, 29)
    dut, per, cycles = run_dog(cfg, [img])
    assert_golden(cfg, img, per[0])
    assert cycles == dut.frame_done_cycles


def test_dog_block_seed_scale_0():
    """Octave 1 seeded from G0 (seed_scale 0, the smallest the configuration allows): golden, and the
    schedule formula."""
    cfg = CFG.replace(seed_scale=0, octaves=2, fifo_depths=(127, 256))
    img = make_image(1, 4, W, H)
    dut, per, cycles = run_dog(cfg, [img])
    assert_golden(cfg, img, per[0])
    assert cycles == dut.frame_done_cycles


def _two_scales(cfg):
    """``cfg`` bypassed to 2 scales (one DoG image; SiftConfig itself needs 4 for Kp): the smallest
    cascade the DoG block accepts."""
    cfg = cfg.replace(seed_scale=1, orimag_scale=1)
    object.__setattr__(cfg, "scales", 2)
    cfg.__dict__["kernels"] = tuple(tuple(ko[:2]) for ko in cfg.kernels)
    return cfg


def test_dog_block_two_scales():
    """The smallest cascade: 2 scales, one subtractor per octave, a one-value DoG word; golden."""
    cfg = _two_scales(CFG)
    img = make_image(0, 6, W, H)
    dut, per, cycles = run_dog(cfg, [img])
    assert cfg.dog_count == 1 and len(dut.dog[0].payload.data) == 1
    assert_golden(cfg, img, per[0])
    assert cycles == dut.frame_done_cycles


def test_dog_block_two_octaves_back_to_back_stalls():
    """Two octaves (30x30 -> 15x15), two different frames back to back, with gaps and stalls."""
    cfg = DEFAULT.replace(width=30, height=30, octaves=2, fifo_depths=(127, 256))
    a, b = make_image(0, 31, 30, 30), coffee(30, 30)
    _, per, _ = run_dog(cfg, [a, b], gap=0.2, stall=0.2, seed=11)
    assert_golden(cfg, a, per[0])
    assert_golden(cfg, b, per[1])


def test_dog_block_one_octave_orimag_from_g0():
    """One octave (no decimator) with OriMag fed from G0 (the Fig. 2 variant): legal, and exact."""
    cfg = DEFAULT.replace(width=21, height=17, octaves=1, fifo_depths=(127,), orimag_scale=0)
    img = make_image(0, 5, 21, 17)
    dut, per, cycles = run_dog(cfg, [img])
    assert_golden(cfg, img, per[0])
    assert cycles == dut.frame_done_cycles


@pytest.mark.parametrize("w,h", [(7, 5), (8, 6), (9, 9), (6, 1), (1, 6), (1, 1)])
def test_decimator(w, h):
    """Even x and even y kept, markers of the ceil(w/2) x ceil(h/2) frame (one-row, one-column and
    one-pixel frames too); three
    frames back to back; 8-bit pixels in and out."""
    frames = [make_image(k % 3, k, w, h) for k in range(3)]
    dut = Decimator(w, h)
    assert dut.i.p.data.shape() == dut.o.p.data.shape() == unsigned(8)
    ow, oh = (w + 1) // 2, (h + 1) // 2
    # One pixel of a 4th frame, collected too, so that the source is done when the sinks are (the
    # dropped odd rows at the end of a frame would otherwise leave it waiting when the run stops).
    items = [p for img in frames for p in frame_payloads(img)] + frame_payloads(frames[0])[:1]
    got, _ = run_streams(dut, {dut.i: items}, {"o": (dut.o, 3 * ow * oh + 1)}, stall=0.3, seed=w,
                         max_cycles=_cycle_budget(len(items), {"stall": 0.3}))
    for k, img in enumerate(frames):
        out = payloads_to_image(got["o"][k * ow * oh:(k + 1) * ow * oh], ow, oh)
        assert np.array_equal(out, decimate(img))


@pytest.mark.parametrize("w,h", [(7, 5), (8, 6)])
def test_decimator_drops_until_first(w, h):
    """Pixels without a `first` are dropped after reset and after a frame's last pixel (two rows and more
    of them each time), so only the two frames come out, each exactly decimated."""
    a, b = make_image(0, 21, w, h), make_image(1, 22, w, h)
    stray = [dict(p, first=0) for p in frame_payloads(make_image(2, 23, w, h))[:2 * w + 3]]
    items = stray + frame_payloads(a) + stray + frame_payloads(b) + frame_payloads(a)[:1]
    dut = Decimator(w, h)
    ow, oh = (w + 1) // 2, (h + 1) // 2
    got, _ = run_streams(dut, {dut.i: items}, {"o": (dut.o, 2 * ow * oh + 1)}, stall=0.2, seed=h,
                         max_cycles=_cycle_budget(len(items), {"stall": 0.2}))
    assert np.array_equal(payloads_to_image(got["o"][:ow * oh], ow, oh), decimate(a))
    assert np.array_equal(payloads_to_image(got["o"][ow * oh:2 * ow * oh], ow, oh), decimate(b))
    assert got["o"][-1]["first"] == 1 and got["o"][-1]["data"] == a[0, 0]


@pytest.mark.parametrize("cfg", [DEFAULT, PAPER, DEFAULT.replace(dog_round_bits=0),
                                 DEFAULT.replace(dog_signed=0, dog_bits=5)],
                         ids=["default", "paper", "no-rounding", "unsigned5"])
def test_subtractor_whole_input_range(cfg):
    """One subtractor alone, over its whole input range (differences the DoG block never sends too):
    the documented port widths, and d == golden.dog.dog at the extremes and on 2000 random pairs."""
    dut = Subtractor(cfg)
    n = 8 + fine_bits(cfg)
    assert dut.a.shape() == dut.b.shape() == unsigned(n) and dut.d.shape() == dog_shape(cfg)
    top = (1 << n) - 1
    rng = np.random.default_rng(n)
    a = np.r_[0, top, 0, top, top // 2, rng.integers(0, top + 1, 2000)]
    b = np.r_[0, 0, top, top, top // 2 + 1, rng.integers(0, top + 1, 2000)]
    got = []

    async def bench(ctx):
        for x, y in zip(a, b):
            ctx.set(dut.a, int(x))
            ctx.set(dut.b, int(y))
            got.append(ctx.get(dut.d))

    sim = Simulator(dut)
    sim.add_testbench(bench)
    sim.run()
    assert np.array_equal(np.array(got), dog(np.stack([b, a]), cfg)[0])


def test_dog_block_structure():
    """Fig. 6: 18 filters and 15 subtractors, named by octave and scale; the full-size (320x240) block
    converts to Verilog."""
    dut = DoGBlock(DEFAULT)
    assert sum(len(f) for f in dut.filters) == 18
    # the figures the module documents: 96 coefficient multipliers, 496,080 memory bits (the Yosys
    # estimate's RAM bits of the DoG block), a one-bit busy
    assert dut.multipliers == 96 and dut.memory_bits == 496_080 and len(dut.busy) == 1
    assert dut.i.p.data.shape() == unsigned(8)                      # camera pixels in, 8-bit G out
    assert all(dut.gauss[o].p.data.shape() == unsigned(8) for o in range(3))
    text = verilog.convert(dut, name="dog_block")
    for o in range(3):
        for s in range(6):
            assert f"oct{o}_gauss{s}" in text
        for s in range(5):
            assert f"oct{o}_dog{s}" in text
        assert f"oct{o}_dog5" not in text and f"oct{o}_gauss6" not in text      # 15 subtractors in all
    assert "oct0_decimate" in text and "oct1_decimate" in text and "oct2_decimate" not in text


# ------------------------------------------------------------------------------------------------
# bad parameters

@pytest.mark.parametrize("kernel,match", [
    ((1, 2, 3, 2, 1), "7 taps"),
    ((2, 5, 13, 18, 13, 5, 2), "end taps"),
    ((1, 5, 13, 18, 13, 6, 1), "symmetric"),
    ((0, 1, -4, 9, -4, 1, 0), "0..255"),
    ((0, 1, 4, 300, 4, 1, 0), "0..255"),
    ((0, 0, 0, 0, 0, 0, 0), "zeros"),
    ((0, 1, 2.0, 3, 2.0, 1, 0), "integers"),
    (5, "sequence"),
])
def test_filter_bad_kernel(kernel, match):
    with pytest.raises(ValueError, match=match):
        GaussianFilter(DEFAULT, kernel, FW, FH)


@pytest.mark.parametrize("w,h", [(6, 14), (20, 3), (20.0, 14)])
def test_filter_bad_size(w, h):
    with pytest.raises(ValueError, match="width|height"):
        GaussianFilter(DEFAULT, DEFAULT.kernels[0][0], w, h)


@pytest.mark.parametrize("w,h", [(0, 5), (5, 0), (0, 0), (-1, 3)])
def test_decimator_bad_size(w, h):
    with pytest.raises(ValueError, match=rf"decimator frame must be at least 1x1, got {w}x{h}$"):
        Decimator(w, h)


def test_dog_block_bad_parameters():
    # A config too small for its deepest octave cannot be built at all...
    with pytest.raises(ValueError, match="smaller than the 7-tap"):
        SiftConfig(width=24, height=24)
    # ...and the block checks what it receives even when the config's own checks were bypassed.
    cfg = SiftConfig(width=W, height=H)
    object.__setattr__(cfg, "width", 40)          # octaves 40x24, 20x12, 10x6
    object.__setattr__(cfg, "height", 24)
    with pytest.raises(ValueError, match="octave 2 is 10x6"):
        DoGBlock(cfg)
    cfg = SiftConfig(width=W, height=H)
    bad = [list(ko) for ko in cfg.kernels]
    bad[1][4] = (2, 5, 13, 18, 13, 5, 2)
    cfg.__dict__["kernels"] = tuple(tuple(ko) for ko in bad)
    with pytest.raises(ValueError, match="octave 1 scale 4: .*end taps"):
        DoGBlock(cfg)
    cfg = SiftConfig(width=W, height=H)
    cfg.__dict__["kernels"] = cfg.kernels[:2]
    with pytest.raises(ValueError, match="kernels"):
        DoGBlock(cfg)
    with pytest.raises(ValueError, match="SiftConfig"):
        DoGBlock(object())
    cfg = SiftConfig(width=W, height=H)
    object.__setattr__(cfg, "orimag_scale", 6)
    with pytest.raises(ValueError, match=r"orimag_scale 6 must be in 0\.\.5$"):
        DoGBlock(cfg)
    cfg = SiftConfig(width=W, height=H)
    object.__setattr__(cfg, "seed_scale", 6)
    with pytest.raises(ValueError, match=r"^seed_scale 6 / orimag_scale 2 must be in 0\.\.5$"):
        DoGBlock(cfg)
    cfg = SiftConfig(width=W, height=H)
    cfg.__dict__["kernels"] = cfg.kernels           # derived at 255: centre taps up to 192
    object.__setattr__(cfg, "coef_max", 100)
    with pytest.raises(ValueError, match=r"^octave 0 scale 0: kernel taps must be in 0\.\.100 "):
        DoGBlock(cfg)
    for name, v, got in (("octaves", 0, "0 and 6"), ("scales", 1, "3 and 1")):
        cfg = SiftConfig(width=W, height=H)
        object.__setattr__(cfg, name, v)
        with pytest.raises(ValueError, match=rf"^need >= 1 octave and >= 2 scales, got {got}$"):
            DoGBlock(cfg)
