# amaranth: UnusedElaboratable=no
"""Kp RTL (hdl/kp/) against golden/kp.py under pysim: features equal after sorting, every decision path."""

import random
import re
import time

import cv2
import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.sim import Simulator

from golden.config import DEFAULT, SiftConfig, preset
from golden.dog import pyramid
from golden.features import FEATURE_DTYPE
from golden.kp import REASONS, candidates, detect, refine
from hdl.kp import Kp, KpBlock, kp_cycles
from hdl.kp.core import divider_schedule
from tests.conftest import photo
from tests.verilog_text import memory_bits

FIELDS = [n for n in FEATURE_DTYPE.names]


def dog_words(d, octave):
    """Arbiter-output payloads of one octave's DoG stack ``d`` (dog_count, H, W), raster order."""
    n, h, w = d.shape
    out = []
    for y in range(h):
        for x in range(w):
            out.append({"index": octave, "payload": {
                "data": [int(v) for v in d[:, y, x]],
                "first": int(x == 0 and y == 0), "eol": int(x == w - 1),
                "last": int(x == w - 1 and y == h - 1)}})
    return out


def interleave(per_octave, seed=0):
    """Merge per-octave word lists at random, keeping each octave's order (as the arbiter may)."""
    rng = random.Random(seed)
    idx = [0] * len(per_octave)
    out = []
    while True:
        live = [o for o, ws in enumerate(per_octave) if idx[o] < len(ws)]
        if not live:
            return out
        o = rng.choices(live, weights=[len(per_octave[k]) for k in live])[0]
        out.append(per_octave[o][idx[o]])
        idx[o] += 1


def to_features(items):
    f = np.zeros(len(items), FEATURE_DTYPE)
    for k, it in enumerate(items):
        for name in FIELDS:
            f[k][name] = it[name]
    return np.sort(f, order=["octave", "y", "x", "scale"]) if len(f) else f


def sort_golden(f):
    return np.sort(f, order=["octave", "y", "x", "scale"]) if len(f) else f


STATUS = ("words_border", "words_noncand", "words_quick", "words_cand", "cycles_border", "cycles_noncand",
          "cycles_cand", "cand_cycles_min", "cand_cycles_max", "check_cycles_min", "check_cycles_max")


def run_kp(cfg, words, n_expected, stall=0.0, seed=0, extra_cycles=40, hold=0):
    """Feed ``words`` into a Kp and record every feature until it is idle; exactly ``n_expected`` must come.
    ``hold``: the sink refuses the first feature for that many cycles once it is offered.

    Returns ``(features (sorted), status dict, cycles)``.
    """
    dut = Kp(cfg)
    limit = 20 * len(words) + 300 * n_expected + 10_000 + hold
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    rng = random.Random(seed)
    got, state = [], {}
    names = list(dut.o.payload.shape().members.keys())

    async def source(ctx):
        for w in words:
            ctx.set(dut.i.payload, w)
            ctx.set(dut.i.valid, 1)
            await ctx.tick().until(dut.i.ready)
        ctx.set(dut.i.valid, 0)
        state["fed"] = True

    async def sink(ctx):
        # Every transfer is recorded until Kp has been idle, with nothing left to feed, for
        # ``extra_cycles``: a feature beyond golden's shows up in ``got`` (and fails the count check).
        t0 = time.perf_counter()
        quiet = 0
        held = 0
        while quiet < extra_cycles:
            ready = 0 if (stall and rng.random() < stall) else 1
            if held < hold and (held or ctx.get(dut.o.valid)):
                ready, held = 0, held + 1
            ctx.set(dut.o.ready, ready)
            _, _, valid, payload, busy, ivalid = await ctx.tick().sample(dut.o.valid, dut.o.payload, dut.busy,
                                                                          dut.i.valid)
            if valid and ready:
                got.append({k: int(payload[k]) for k in names})
            state["busy_cycles"] = state.get("busy_cycles", 0) + int(busy)
            state["accepts"] = state.get("accepts", 0) + int(ivalid and not busy)
            idle = state.get("fed") and not (valid or busy or ivalid)
            quiet = quiet + 1 if idle else 0
            assert time.perf_counter() - t0 < 600
        for k in STATUS:
            state[k] = ctx.get(dut.stats[k])
        state["outcomes"] = {r: int(ctx.get(dut.stats.outcomes[j])) for j, r in enumerate(REASONS)}

    async def clock(ctx):
        n = 0
        while True:
            await ctx.tick()
            n += 1
            state["cycles"] = n
            if n > limit:
                raise TimeoutError(f"{len(got)}/{n_expected} features after {n} cycles: {got[-3:]}")

    sim.add_testbench(source, background=True)
    sim.add_testbench(clock, background=True)
    sim.add_testbench(sink)
    sim.run()
    assert len(got) == n_expected, (len(got), n_expected)
    return to_features(got), state, state["cycles"]


def golden_outcomes(dogs, cfg):
    seen = {r: 0 for r in REASONS}
    for d in dogs:
        s, y, x = candidates(d, cfg)
        _, reason, _ = refine(d, s, y, x, cfg)
        for r in reason:
            seen[REASONS[r]] += 1
    return seen


def check_frame(cfg, dogs, seed=0, stall=0.0):
    gold, stats = detect(dogs, cfg)
    words = interleave([dog_words(d, o) for o, d in enumerate(dogs)], seed)
    t = time.time()
    got, st, cyc = run_kp(cfg, words, len(gold), stall=stall, seed=seed)
    print(f"\n{len(words)} words, {len(gold)} features, {cyc} cycles in {time.time() - t:.1f} s; "
          + ", ".join(f"{k}={st[k]}" for k in STATUS))
    assert np.array_equal(got, sort_golden(gold)), (got, gold)
    # Word classes and outcomes agree with golden's accounting.
    assert st["words_border"] == sum(s.border for s in stats)
    assert st["words_noncand"] == sum(s.noncandidate for s in stats)
    assert st["words_cand"] == sum(s.candidate_words for s in stats)
    assert st["words_quick"] == sum(s.quick for s in stats)
    assert st["outcomes"] == golden_outcomes(dogs, cfg), st["outcomes"]
    if not stall:
        check_cycles(st, dogs, cfg)
    return st


def test_photo_bit_exact():
    """coffee.png downscaled to 64x48, 3 octaves, the paper's unsigned 5-bit DoG."""
    cfg = SiftConfig(width=64, height=48)
    _, dogs = pyramid(photo("coffee", (64, 48)), cfg)
    st = check_frame(cfg, dogs, seed=1)
    KP_CYCLES = kp_cycles(cfg)
    # Constant cycle costs of the documented state machine.
    assert st["cycles_border"] == KP_CYCLES["border"] * st["words_border"]
    assert st["cycles_noncand"] == (KP_CYCLES["noncand"] * (st["words_noncand"] - st["words_quick"])
                                    + KP_CYCLES["quick"] * st["words_quick"])
    assert st["check_cycles_min"] >= KP_CYCLES["check_singular"]
    assert st["cand_cycles_max"] >= KP_CYCLES["cand_keep"]


def test_contrast_exactly_at_the_threshold_is_kept():
    """Two single-pixel extrema whose refined contrast is exactly +threshold and -threshold (symmetric
    neighbours: offset 0, contrast = D * 2**kp_frac_bits): eq. 5 keeps |contrast| >= threshold, both."""
    cfg = PATH_CFG
    lsb = int(cfg.contrast_threshold_lsb)
    assert lsb << cfg.kp_frac_bits == cfg.contrast_threshold_fx
    d = np.zeros((cfg.dog_count, 24, 24), np.int16)
    d[2, 9, 9], d[2, 14, 15] = lsb, -lsb
    gold, _ = detect([d], cfg)
    assert sorted(gold["contrast"].tolist()) == [-cfg.contrast_threshold_fx, cfg.contrast_threshold_fx]
    check_frame(cfg, [d])


def edge_peak(d, y, x, c, dx_drop, dy_drop):
    """A maximum ``c`` at scale 2, pixel (x, y) with symmetric neighbours (g' = 0, offset 0, H' diagonal):
    ``c - dx_drop`` left and right, ``c - dy_drop`` above and below, ``c - dx_drop`` on the diagonals
    (b = 0), ``c // 2`` over the 3x3 of scales 1 and 3. Then ``a = -8 dx_drop``, ``e = -8 dy_drop``."""
    d[1:4, y - 1:y + 2, x - 1:x + 2] = c // 2
    d[2, y - 1:y + 2, x - 1:x + 2] = c - dx_drop
    d[2, y - 1, x] = d[2, y + 1, x] = c - dy_drop
    d[2, y, x] = c


def test_edge_ratio_exactly_at_its_bound_is_rejected():
    """Eq. 7 keeps a point only when ``tr^2 r < (r + 1)^2 det`` (strict). ``a = -80, e = -8, b = 0`` with
    r = 10 gives 10 * 88^2 = 121 * 640 exactly: rejected as an edge; ``e = -16`` is inside: kept."""
    cfg = PATH_CFG
    assert cfg.edge_r == 10
    d = np.zeros((cfg.dog_count, 24, 24), np.int16)
    edge_peak(d, 8, 8, 100, 10, 1)
    edge_peak(d, 15, 15, 100, 10, 2)
    assert golden_outcomes([d], cfg) == dict({r: 0 for r in REASONS}, accepted=1, edge=1)
    gold, _ = detect([d], cfg)
    assert (int(gold["x"][0]), int(gold["y"][0])) == (15, 15)
    check_frame(cfg, [d])


def test_octaves_served_are_checked():
    """A core serves octaves of the configuration: 0..octaves-1, at least one; a bad list is refused with
    its reason."""
    assert Kp(DEFAULT, octaves=(0,)).octaves == (0,) and Kp(DEFAULT, octaves=[1, 2]).octaves == (1, 2)
    assert len(Kp(DEFAULT).busy) == 1
    for bad in ((), (3,), (-1,), (0, 3)):
        with pytest.raises(ValueError, match=rf"^octaves must name octaves of the configuration \(0\.\.2\), "
                                             rf"got {re.escape(repr(bad))}$"):
            Kp(DEFAULT, octaves=bad)


def test_extremum_exactly_at_its_threshold_is_a_candidate():
    """|D| exactly the extremum threshold is a candidate (``>=``; refused later for its low contrast, as
    golden counts it); one LSB less is not."""
    cfg = PATH_CFG
    t = int(cfg.extremum_threshold_lsb)
    d = np.zeros((cfg.dog_count, 24, 24), np.int16)
    d[2, 9, 9], d[2, 14, 15], d[2, 9, 16] = t, -t, t - 1
    st = check_frame(cfg, [d])
    assert st["words_cand"] == 2, st


def test_words_before_the_first_first_are_ignored():
    """After reset, words without ``first`` are not a frame: nothing comes of them (they are counted as
    border words), and the frame that follows gives golden's features and accounting. The stray words:
    part of a frame starting mid-row, then a whole frame's worth (enough rows to reach interior centres,
    were they taken for a frame)."""
    d = smooth_stack(PATH_SEEDS[1])
    gold, stats = detect([d], PATH_CFG)
    stray = [{"index": 0, "payload": dict(w["payload"], first=0, last=0)}
             for w in dog_words(d, 0)[30:90] + dog_words(smooth_stack(PATH_SEEDS[2]), 0)]
    got, st, _ = run_kp(PATH_CFG, stray + dog_words(d, 0), len(gold))
    assert np.array_equal(got, sort_golden(gold))
    assert st["words_border"] == sum(s.border for s in stats) + len(stray)
    assert st["words_noncand"] == sum(s.noncandidate for s in stats)


def test_cycle_model_and_storage_literals():
    """The figures of the documented state machine (docs/design.md "Kp block"), pinned as literals (the
    RTL's cycles are measured against ``kp_cycles`` elsewhere; these catch a change of the model itself):
    the 9-step divider (8 with the paper's 0.5 threshold, 12 when the threshold's lowest set bit is bit
    0), the worst single check (138 cycles; 134 with the paper preset) and the row storage (161,280 bits;
    94,080 with the paper's 5-bit DoG; the Yosys estimate's RAM bits of the Kp block)."""
    paper = DEFAULT.replace(**preset("paper"))
    assert divider_schedule(DEFAULT) == (9, 2, 9) and kp_cycles(DEFAULT)["check_max"] == 138
    assert kp_cycles(DEFAULT)["cand_keep"] == 45 and kp_cycles(DEFAULT)["check_keep"] == 32
    assert divider_schedule(paper) == (8, 0, 8) and kp_cycles(paper)["check_max"] == 134
    assert divider_schedule(DEFAULT.replace(refine_margin=1)) == (9, 8, 12)
    assert Kp(DEFAULT).memory_bits == 161_280 and Kp(paper).memory_bits == 94_080


@pytest.mark.parametrize("dy,dx", [(-1, -1), (-1, 1), (1, -1), (1, 1)])
def test_one_neighbour_decides(dy, dx):
    """A peak beaten only by one diagonal neighbour in its own scale (each of the four corners of the
    window in turn): that neighbour is the extremum, the peak a non-candidate, as golden says."""
    d = np.zeros((PATH_CFG.dog_count, 24, 24), np.int16)
    for y0, x0 in ((9, 9), (14, 15)):
        d[2, y0, x0] = 40
        d[2, y0 + dy, x0 + dx] = 41
    check_frame(PATH_CFG, [d])


def test_verilog_converts():
    """Kp for the default (signed 9-bit DoG) and the paper's configuration, with the shared multipliers
    of docs/design.md "Kp block" (three 27x14-bit; 19x10 with the paper's 5-bit DoG) and its documented
    row storage (``memory_bits``, equal to the memories of the Verilog), and the whole FIFOs + arbiter + Kp."""
    def multipliers(text):
        return sorted(re.findall(r"(?:wire|reg) (?:signed )?\[(\d+):0\] (mul\d_[ab])\b", text))

    for cfg, (a, b) in ((DEFAULT, (27, 14)), (DEFAULT.replace(**preset("paper")), (19, 10))):
        text = verilog.convert(Kp(cfg), name="kp")
        assert "module kp" in text
        assert multipliers(text) == sorted([(str(a - 1), f"mul{j}_a") for j in range(3)]
                                           + [(str(b - 1), f"mul{j}_b") for j in range(3)])
        assert memory_bits(text) == Kp(cfg).memory_bits
    assert "module kp_block" in verilog.convert(KpBlock(DEFAULT), name="kp_block")


# --------------------------------------------------------------------------------------------------
# every decision path, on synthetic signed 9-bit DoG stacks

#: Signed 9-bit DoG at LSB 1/2 (contrast 1.5 grey levels = 3 LSBs, extremum 0.5 = 1 LSB) and the paper's move
#: threshold 0.5 (refine_margin 0); the seeds below were found for it.
PATH_CFG = SiftConfig(width=24, height=24, octaves=1, dog_signed=True, dog_bits=9, dog_frac_bits=1, refine_margin=0,
                      fifo_depths=(127,))
#: Seeds of random smooth stacks (found by searching with golden, like
#: tests/test_golden.py::test_each_rejection_path_is_reachable) that together reach every outcome but
#: "singular", which :func:`plant_singular` adds.
PATH_SEEDS = (0, 2, 8)


def smooth_stack(seed, shape=(5, 24, 24)):
    rng = np.random.default_rng(seed)
    d = rng.normal(0, 40, shape).astype(np.float32)
    d = np.stack([cv2.GaussianBlur(p, (0, 0), rng.uniform(0.6, 2.0)) for p in d])
    return np.clip(np.round(d), -256, 255).astype(np.int16)


def plant_singular(d, y=6, x=6):
    """A strict maximum at scale 2 whose H' is singular: Hxx = Hyy = -80, Hxy = 80, Hxs = Hys = 0."""
    d = d.copy()
    d[1:4, y - 1:y + 2, x - 1:x + 2] = 60
    d[2, y - 1:y + 2, x - 1:x + 2] = 90
    d[2, y - 1, x + 1] = d[2, y + 1, x - 1] = 50
    d[2, y, x] = 100
    return d


#: Seeds of rougher stacks (uniform noise, blur sigma 0.3-1) where points kept after 1, 2 and 3 moves occur.
ROUGH_SEEDS = (1012, 1035)


def rough_stack(seed, shape=(5, 24, 24)):
    rng = np.random.default_rng(seed)
    d = rng.integers(-256, 256, shape).astype(np.float32)
    sig = rng.uniform(0.3, 1.0)
    d = np.stack([cv2.GaussianBlur(p, (0, 0), sig) for p in d])
    return np.clip(np.round(d), -256, 255).astype(np.int16)


#: With the default move threshold 0.75 (refine_margin 64) points move less: two more rough stacks bring
#: a "window" rejection and a point kept after three moves.
MARGIN_SEEDS = (1004, 1030)


def path_stacks(margin=False):
    return ([plant_singular(smooth_stack(PATH_SEEDS[0]))] + [smooth_stack(s) for s in PATH_SEEDS[1:]]
            + [rough_stack(s) for s in ROUGH_SEEDS + (MARGIN_SEEDS if margin else ())])


def check_stacks(cfg, stacks):
    """One octave's frames ``stacks`` back to back through Kp: its features equal golden's and so do its
    outcome counts, its cycle counters add up and its candidate cycles are the documented model's;
    returns ``(golden outcomes, golden features, status)``."""
    seen = golden_outcomes(stacks, cfg)
    gold = np.concatenate([detect([d], cfg)[0] for d in stacks])
    words = [w for d in stacks for w in dog_words(d, 0)]
    got, st, cyc = run_kp(cfg, words, len(gold))
    print(f"\n{len(words)} words, {len(gold)} features, {cyc} cycles; outcomes {st['outcomes']}; "
          + ", ".join(f"{k}={st[k]}" for k in STATUS))
    assert np.array_equal(got, sort_golden(gold))
    assert st["outcomes"] == seen
    check_cycles(st, stacks, cfg)
    return seen, gold, st


def candidate_words(s, y, x):
    """Candidate indices grouped by word (pixel), each group in ascending scale order: the order in which
    Kp checks a word's candidate scales."""
    words = {}
    for i in np.lexsort((s, x, y)):
        words.setdefault((int(y[i]), int(x[i])), []).append(int(i))
    return list(words.values())


def candidate_cycles(dogs, cfg):
    """The cycles Kp spends on the candidate words of the frames ``dogs`` (one octave each, no output
    stall), from the documented costs (:func:`kp_cycles`) and golden's refinement of each candidate:
    EXT's 12 cycles, then per candidate scale in ascending order a reload when the previous scale's point
    moved in x or y, the final check by its outcome, each move made (x/y or scale only), and the last NEXT."""
    c = kp_cycles(cfg)
    last = {"singular": "check_singular", "moves": "check_reject", "border": "check_reject",
            "window": "check_reject", "contrast": "check_contrast", "edge": "check_contrast",
            "accepted": "check_keep"}
    total = 0
    for d in dogs:
        s, y, x = candidates(d, cfg)
        _, reason, solves, xy = refine(d, s, y, x, cfg, xy_moves=True)
        for word in candidate_words(s, y, x):
            total += c["noncand"] + 1
            for k, i in enumerate(word):
                if k and xy[word[k - 1]]:
                    total += c["reload"]
                total += c[last[REASONS[reason[i]]]] + xy[i] * c["move_xy"] + (solves[i] - 1 - xy[i]) * c["move_s"]
    return int(total)


def check_cycles(st, dogs, cfg):
    """Kp's per-class cycle counters add up to the cycles the testbench saw: one per accepted word (its
    IDLE cycle) plus every cycle Kp was busy (no output stall, no saturated word); its candidate words'
    cycles are :func:`candidate_cycles` of the frames ``dogs``."""
    assert st["cycles_border"] + st["cycles_noncand"] + st["cycles_cand"] == st["accepts"] + st["busy_cycles"], st
    assert st["accepts"] == st["words_border"] + st["words_noncand"] + st["words_cand"], st
    model = candidate_cycles(dogs, cfg)
    assert st["cycles_cand"] == model, (st["cycles_cand"], model)


@pytest.mark.parametrize("margin", [0, 64])
def test_every_decision_path(margin):
    """Frames of one octave, back to back: every golden outcome occurs, points are kept after 0..3 moves,
    and the RTL agrees; at the paper's move threshold 0.5 and at the default 0.75 (refine_margin 64)."""
    cfg = PATH_CFG.replace(refine_margin=margin)
    seen, gold, st = check_stacks(cfg, path_stacks(margin > 0))
    assert all(seen[r] > 0 for r in REASONS), seen
    assert set(gold["moves"].tolist()) == set(range(cfg.max_moves + 1))
    KP_CYCLES = kp_cycles(cfg)
    assert st["cycles_border"] == KP_CYCLES["border"] * st["words_border"]
    assert st["cycles_noncand"] == (KP_CYCLES["noncand"] * (st["words_noncand"] - st["words_quick"])
                                    + KP_CYCLES["quick"] * st["words_quick"])
    assert st["check_cycles_min"] == KP_CYCLES["check_singular"]
    # a point kept after three x/y moves (its window already loaded): check_keep + 3 * move_xy
    assert st["check_cycles_max"] == KP_CYCLES["check_keep"] + 3 * KP_CYCLES["move_xy"]
    assert st["check_cycles_max"] <= KP_CYCLES["check_max"]



def three_scale_stack(seed, cfg=PATH_CFG, size=24):
    """Noise with columns ``0, h, -h, h, 0`` over the five scales (candidates at scales 1, 2 and 3 of one
    word) whose scale-1 point has a right neighbour close to ``h``, so that it tends to move in x."""
    rng = np.random.default_rng(seed)
    d = rng.integers(-40, 41, (cfg.dog_count, size, size)).astype(np.int16)
    for y in range(6, size - 6, 5):
        for x in range(6, size - 6, 5):
            h = int(rng.integers(120, 250))
            d[:, y, x] = [0, h, -h, h, 0]
            d[1, y, x + 1] = h - int(rng.integers(1, 30))
    return d


def test_a_scale_after_a_reload_reloads_no_more():
    """A word with three candidate scales whose first point moves in x (the window leaves the centre)
    and whose second does not: the second reloads the window, the third finds it at the centre and
    needs no reload. Kp's candidate cycles equal the documented model's (:func:`candidate_cycles`)."""
    d = three_scale_stack(0)
    s, y, x = candidates(d, PATH_CFG)
    _, _, _, xy = refine(d, s, y, x, PATH_CFG, xy_moves=True)
    assert any(len(w) == 3 and xy[w[0]] and not xy[w[1]] for w in candidate_words(s, y, x))
    check_stacks(PATH_CFG, [d])


def test_odd_move_threshold_decides_in_time():
    """A move threshold whose lowest set bit is bit 0 (``refine_margin = 1``): the divider's decision step
    is its last (schedule (9, 8, 12)), so the border and window tests of a move must be registered by
    then; RTL == golden on the decision-path frames, border and window outcomes among them."""
    cfg = PATH_CFG.replace(refine_margin=1)
    assert divider_schedule(cfg) == (9, 8, 12)
    seen, _, _ = check_stacks(cfg, path_stacks(False))
    assert seen["border"] > 0 and seen["window"] > 0, seen


def uniform_stack(cfg, seed, shape=(5, 24, 24)):
    """Unsmoothed uniform DoG over the whole range: large derivatives, the widths' worst region."""
    rng = np.random.default_rng(seed)
    return rng.integers(cfg.dog_min, cfg.dog_max + 1, shape).astype(np.int16)


def test_full_range_values():
    """Uniform random DoG values over the full signed 9-bit and unsigned 5-bit ranges (one frame each,
    in one run per config): bit-exact, so no intermediate overflows its derived width; the word classes
    (the unsigned pre-test rejects minima at once) as golden counts them."""
    for cfg in (PATH_CFG, PATH_CFG.replace(dog_signed=False, dog_bits=5)):
        check_frame(cfg, [uniform_stack(cfg, 11)])


def extreme_stack(cfg, seed, size=48):
    """Centres at the DoG range's ends with every neighbour at one end or the other (a minimum among
    values at the top or one above the bottom, or the converse): the cofactors, the determinant and the
    numerators near the worst cases their widths are derived from, which uniform values rarely reach."""
    rng = np.random.default_rng(seed)
    lo, hi = cfg.dog_min, cfg.dog_max
    d = np.zeros((cfg.dog_count, size, size), np.int16)
    for y in range(6, size - 6, 4):
        for x in range(6, size - 6, 4):
            s = int(rng.integers(1, cfg.dog_count - 1))
            low = bool(rng.integers(2))
            block = rng.choice([hi, lo + 1] if low else [lo, hi - 1], size=(3, 3, 3))
            block[1, 1, 1] = lo if low else hi
            d[s - 1:s + 2, y - 1:y + 2, x - 1:x + 2] = block
    return d


def test_extreme_valued_neighbourhoods():
    """Every centre an extremum of end-of-range values (:func:`extreme_stack`): bit-exact, so no
    intermediate is narrower than its worst case."""
    cfg = PATH_CFG.replace(width=48, height=48)
    check_frame(cfg, [extreme_stack(cfg, 1)])


@pytest.mark.parametrize("r", [1, 2, 12])
def test_edge_test_at_extreme_curvature(r):
    """A maximum at the top of the DoG range with all 26 neighbours at the bottom, and the converse
    minimum: ``a = e = -8 span``, ``b = 0``, so ``tr^2 r = 256 span^2 r`` against ``(r + 1)^2 det =
    64 span^2 (r + 1)^2``, the largest the edge test's products reach. Kept for every r > 1 (4 r < (r + 1)^2),
    rejected as an edge at r = 1 (equality); other ratios than the default 10 give other widths."""
    cfg = PATH_CFG.replace(edge_r=r)
    d = np.zeros((cfg.dog_count, 24, 24), np.int16)
    for (y, x), (c, around) in (((8, 8), (cfg.dog_max, cfg.dog_min)), ((15, 15), (cfg.dog_min, cfg.dog_max))):
        d[1:4, y - 1:y + 2, x - 1:x + 2] = around
        d[2, y, x] = c
    gold, _ = detect([d], cfg)
    planted = {(int(f["x"]), int(f["y"])) for f in gold} & {(8, 8), (15, 15)}
    assert planted == ({(8, 8), (15, 15)} if r > 1 else set()), planted
    check_frame(cfg, [d])


def test_offsets_at_the_ends_of_their_range():
    """With the move threshold 129/256 (``refine_margin = 1``) an accepted offset reaches +128, one below
    the threshold: rough stacks (seeds found with golden) whose kept points have ``off_x``, ``off_s`` and
    ``off_y`` exactly +128, bit-exact (so every offset's width holds it)."""
    cfg = PATH_CFG.replace(refine_margin=1)
    top = cfg.refine_threshold_fx - 1
    stacks = [rough_stack(s) for s in (2, 18, 26)]
    _, gold, _ = check_stacks(cfg, stacks)
    assert all(np.any(gold[f] == top) for f in ("off_x", "off_y", "off_s")), top


def test_window_reaches_the_last_interior_column_of_a_wide_row():
    """Width 66 (2**6 + 2) with the smallest border (``window_rows = 0``, ``kp_border = 2``): a window
    centred on the last interior column 63 reads column 64, which needs one bit more than 63. A centre
    beaten by its neighbour in column 64 is no candidate; a maximum there keeps the offset that column
    gives it."""
    cfg = PATH_CFG.replace(width=66, window_rows=0, kp_border=2)
    d = np.zeros((cfg.dog_count, 24, 66), np.int16)
    d[2, 8, 63], d[2, 8, 64] = 100, 120
    d[2, 15, 63], d[2, 15, 64] = 100, 90
    d[2, 15, 62] = 20
    gold, _ = detect([d], cfg)
    assert [(int(f["x"]), int(f["y"])) for f in gold] == [(63, 15)] and gold["off_x"][0] > 0, gold
    check_frame(cfg, [d])


def test_last_interior_row_of_a_tall_frame():
    """Height 33 (2**5 + 1) with the smallest border (``window_rows = 0``, ``kp_border = 2``, lag 2): the
    last interior row 30 is processed when the words of row 32 arrive, a row count that needs one bit
    more than 31. A maximum on row 30 is a feature."""
    cfg = PATH_CFG.replace(height=33, window_rows=0, kp_border=2)
    d = np.zeros((cfg.dog_count, 33, 24), np.int16)
    d[2, 30, 9], d[2, 30, 10] = 100, 60
    gold, _ = detect([d], cfg)
    assert [(int(f["x"]), int(f["y"])) for f in gold] == [(9, 30)], gold
    check_frame(cfg, [d])


def test_switches_of_fig2():
    """``refine=False`` (offsets 0, no moves) and ``stability=False`` (no eq. 5-7) behave like golden."""
    d = smooth_stack(PATH_SEEDS[2])
    for cfg in (PATH_CFG.replace(refine=False), PATH_CFG.replace(stability=False)):
        gold, _ = detect([d], cfg)
        got, st, _ = run_kp(cfg, dog_words(d, 0), len(gold))
        assert np.array_equal(got, sort_golden(gold))
        assert st["outcomes"] == golden_outcomes([d], cfg)


def test_rejects_infeasible_lag():
    with pytest.raises(ValueError, match="kp_border"):
        Kp(PATH_CFG.replace(kp_border=2))


def test_strict_extremum_without_tiebreak():
    """``extremum_tiebreak = 0`` (the paper's test: greater than all 26 neighbours): on a stack quantised
    to plateaus the strict and the tie-broken test keep different points (34 and 39 here); the RTL follows
    the strict one exactly."""
    d = (rough_stack(ROUGH_SEEDS[0]) // 4) * 4
    cfg = PATH_CFG.replace(extremum_tiebreak=False)
    assert len(detect([d], cfg)[0]) != len(detect([d], PATH_CFG)[0])
    check_frame(cfg, [d])


def test_cycle_counters_saturate():
    """The first feature refused for 70,000 cycles: the word and the check in progress wait that long,
    and their cycle statistics stop at 65,535 (16-bit, saturating) instead of wrapping."""
    d = rough_stack(ROUGH_SEEDS[0])
    gold, _ = detect([d], PATH_CFG)
    got, st, _ = run_kp(PATH_CFG, dog_words(d, 0), len(gold), hold=70_000)
    assert np.array_equal(got, sort_golden(gold))
    assert st["cand_cycles_max"] == 0xFFFF and st["check_cycles_max"] == 0xFFFF, st


def test_other_parameters():
    """Everything derived from cfg: a 2-row window (8-row buffers, lag 4), 5 moves, Q.10 offsets, other
    thresholds; with random back-pressure on the feature stream."""
    cfg = PATH_CFG.replace(window_rows=2, max_moves=5, kp_border=4, kp_frac_bits=10, edge_r=12,
                           contrast_threshold=1.5, extremum_threshold=3)
    d = rough_stack(ROUGH_SEEDS[1])
    gold, _ = detect([d], cfg)
    seen = golden_outcomes([d], cfg)
    assert seen["moves"] + seen["window"] + seen["border"] > 0 and seen["accepted"] > 0, seen
    got, st, _ = run_kp(cfg, dog_words(d, 0), len(gold), stall=0.3, seed=2)
    print(f"\n{len(gold)} features, outcomes {seen}")
    assert np.array_equal(got, sort_golden(gold))
    assert st["outcomes"] == seen
