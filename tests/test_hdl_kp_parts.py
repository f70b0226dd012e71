# amaranth: UnusedElaboratable=no
"""The components of the Kp block, each driven alone under pysim against a Python reference of what it
computes: the row store (hdl/kp/rowstore.py) against the DoG stacks it stores, the shared multipliers
(hdl/kp/multipliers.py) against eq. 4-7's formulas, the dividers (hdl/kp/divider.py) against integer
division and golden's move rules, the counters (hdl/kp/counters.py) against a model of the events."""

import random

import numpy as np
import pytest
from amaranth.sim import Simulator

from golden.config import DEFAULT, SiftConfig, preset
from golden.kp import REASONS, _own_pixel_scale_test
from hdl.kp.counters import NO_OUTCOME, KpCounters
from hdl.kp.divider import OffsetDividers, divider_schedule
from hdl.kp.multipliers import OPERANDS, SharedMultipliers
from hdl.kp.refine import CHECK_PROGRAM, MUL_LATENCY, SOLVE_PROGRAM, kp_widths
from hdl.kp.rowstore import LOAD_STEPS, RowStore

#: Two octaves (48x40 and 24x20), signed 9-bit DoG, the paper's move threshold 0.5.
CFG2 = SiftConfig(width=48, height=40, octaves=2, dog_signed=True, dog_bits=9, dog_frac_bits=1, refine_margin=0,
                  fifo_depths=(127, 127))
PAPER = DEFAULT.replace(**preset("paper"))


def run(dut, bench):
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()


# --------------------------------------------------------------------------------------------------
# row store


def octave_words(d):
    """Raster-order words of one octave's DoG stack ``d`` (dog_count, H, W)."""
    n, h, w = d.shape
    return [{"data": [int(v) for v in d[:, y, x]], "first": int(x == 0 and y == 0), "eol": int(x == w - 1),
             "last": int(x == w - 1 and y == h - 1), "x": x, "y": y} for y in range(h) for x in range(w)]


def pre_bits(test, y, x):
    """The own-pixel test bits of pixel (x, y) as the row store packs them (bit s-1: scale s)."""
    return sum(int(test[s, y, x]) << s for s in range(test.shape[0]))


@pytest.mark.parametrize("cfg", [CFG2, CFG2.replace(window_rows=2, kp_border=4)], ids=["rows6", "rows8"])
def test_row_store(cfg):
    """Two octaves' frames interleaved at random (after stray words before any ``first``): per word the
    centre (x, y - L), its slot, ``interior`` and the read-ahead own-pixel test of the next centre in the
    row equal the model's; then windows loaded anywhere in the rows kept equal the stacks' 3x3 blocks."""
    rng = np.random.default_rng(1)
    sizes = [cfg.octave_size(o) for o in range(cfg.octaves)]
    dut = RowStore(cfg, sizes)
    R, L, b = dut.rows, cfg.kp_lag, cfg.kp_border
    stacks = [rng.integers(cfg.dog_min, cfg.dog_max + 1, (cfg.dog_count, h, w)) for w, h in sizes]
    # A plateau makes the own-pixel test vary: some middle scales beat their scale neighbours.
    for d in stacks:
        d[2, ::3, ::2] = cfg.dog_max
    tests = [_own_pixel_scale_test(d, cfg) for d in stacks]
    per_octave = [octave_words(d) for d in stacks]
    stray = [dict(w, first=0, last=0) for w in per_octave[0][30:60]]
    pyrng = random.Random(2)
    order, idx = [], [0, 0]
    while any(idx[o] < len(per_octave[o]) for o in range(2)):
        live = [o for o in range(2) if idx[o] < len(per_octave[o])]
        o = pyrng.choices(live, weights=[len(per_octave[k]) - idx[k] for k in live])[0]
        order.append((o, per_octave[o][idx[o]]))
        idx[o] += 1
    checked = {"words": 0, "interior": 0, "pre": 0, "pre_set": 0, "windows": 0}

    async def bench(ctx):
        for o, w in [(0, s) for s in stray]:
            ctx.set(dut.word, {k: w[k] for k in ("data", "first", "eol", "last")})
            ctx.set(dut.octave, o)
            ctx.set(dut.write, 1)
            assert not ctx.get(dut.interior)
            await ctx.tick()
        for o, w in order:
            ctx.set(dut.word, {k: w[k] for k in ("data", "first", "eol", "last")})
            ctx.set(dut.octave, o)
            ctx.set(dut.write, 1)
            ctx.set(dut.rd_octave, o)
            (wd, h), x, y = sizes[o], w["x"], w["y"]
            assert (ctx.get(dut.x), ctx.get(dut.y), ctx.get(dut.slot)) == (x, (y - L) % (1 << len(dut.y)),
                                                                              (y - L) % R)
            inside = b <= x <= wd - 1 - b and b + L <= y <= h - 1 - b + L
            assert ctx.get(dut.interior) == inside
            checked["words"] += 1
            checked["interior"] += inside
            await ctx.tick()
            ctx.set(dut.write, 0)
            await ctx.tick()
            # the read-ahead, two cycles after the write: the stored test of the next centre in the row
            if 0 <= y - L and x < wd - 1:
                want = pre_bits(tests[o], y - L, x + 1)
                assert ctx.get(dut.pre) == want, (o, x, y)
                checked["pre"] += 1
                checked["pre_set"] += want != 0
        # windows: every row with both neighbours still among the R rows kept
        for o, ((wd, h), d) in enumerate(zip(sizes, stacks)):
            ctx.set(dut.rd_octave, o)
            for y in range(h - R + 1, h - 1):
                for x in sorted(pyrng.sample(range(1, wd - 1), 4)) + [1, wd - 2]:
                    ctx.set(dut.win_x, x)
                    ctx.set(dut.win_slot, y % R)
                    assert (ctx.get(dut.slot_up), ctx.get(dut.slot_down)) == ((y - 1) % R, (y + 1) % R)
                    ctx.set(dut.load, 1)
                    await ctx.tick()
                    ctx.set(dut.load, 0)
                    ctx.set(dut.step, 1)
                    for k in range(LOAD_STEPS + 1):
                        assert ctx.get(dut.loaded) == (k == LOAD_STEPS)
                        await ctx.tick()
                    ctx.set(dut.step, 0)
                    assert not ctx.get(dut.loaded)
                    win = ctx.get(dut.window)
                    got = np.array([[[win[3 * dy + dx][s] for dx in range(3)] for dy in range(3)]
                                    for s in range(cfg.dog_count)])
                    assert np.array_equal(got, d[:, y - 1:y + 2, x - 1:x + 2]), (o, x, y)
                    checked["windows"] += 1

    run(dut, bench)
    assert checked["interior"] > 50 and checked["pre_set"] > 20 and checked["windows"] > 20, checked
    assert dut.memory_bits == R * sum(w for w, _ in sizes) * (cfg.dog_count * cfg.dog_bits + cfg.dog_count - 2)


# --------------------------------------------------------------------------------------------------
# shared multipliers


def solve_reference(v):
    """Eq. 4 by the formulas of golden.kp._solve (numerators A g', not negated)."""
    a, b, c, e, f, i = (v[k] for k in ("a", "b", "c_h", "e", "f", "i"))
    A00, A01, A02 = e * i - f * f, c * f - b * i, b * f - c * e
    A11, A12, A22 = a * i - c * c, b * c - a * f, a * e - b * b
    g0, g1, g2 = v["g0"], v["g1"], v["g2"]
    return {"A00": A00, "A01": A01, "A02": A02, "A11": A11, "A12": A12, "A22": A22,
            "det": a * A00 + b * A01 + c * A02,
            "n0": A00 * g0 + A01 * g1 + A02 * g2, "n1": A01 * g0 + A11 * g1 + A12 * g2,
            "n2": A02 * g0 + A12 * g1 + A22 * g2}


def check_reference(v, r):
    """Eq. 5-7's products (golden.kp.refine): g' . off, tr^2, det2 and the edge test's two sides."""
    det2 = v["a"] * v["e"] - v["b"] ** 2
    return {"dot": v["g0"] * v["off0"] + v["g1"] * v["off1"] + v["g2"] * v["off2"], "trsq": v["tr"] ** 2,
            "det2": det2, "lhs": v["tr"] ** 2 * r, "rhs": det2 * (r + 1) ** 2}


def random_operands(cfg, rng, extreme=False):
    b = kp_widths(cfg)
    return {k: (rng.choice((-1, 1)) * b[k] if extreme else rng.randint(-b[k], b[k])) for k in OPERANDS}


@pytest.mark.parametrize("cfg", [DEFAULT, PAPER], ids=["default", "paper"])
def test_shared_multipliers(cfg):
    """Solve then check on random operands (and at the ends of their ranges): the accumulators equal the
    formulas in the cycle that flags the program's last step, ``len(program) + MUL_LATENCY`` issues
    after its start; a check started straight after loading operands (no solve) as well."""
    dut = SharedMultipliers(cfg)
    rng = random.Random(3)
    cases = [random_operands(cfg, rng) for _ in range(12)] + [random_operands(cfg, rng, True) for _ in range(4)]

    async def program(ctx, start, last, length):
        ctx.set(start, 1)
        await ctx.tick()
        ctx.set(start, 0)
        ctx.set(dut.issue, 1)
        for k in range(length):
            assert ctx.get(last) == (k == length - 1)
            if k < length - 1:
                await ctx.tick()
        ctx.set(dut.issue, 0)

    async def bench(ctx):
        for n, v in enumerate(cases):
            ctx.set(dut.operands, {k: (0 if k.startswith("off") else x) for k, x in v.items()})
            if n % 4 != 3:
                await program(ctx, dut.solve, dut.solve_last, len(SOLVE_PROGRAM) + MUL_LATENCY)
                for k, want in solve_reference(v).items():
                    assert ctx.get(dut.acc[k]) == want, (n, k)
                await ctx.tick()
            ctx.set(dut.operands, v)
            await program(ctx, dut.check, dut.check_last, len(CHECK_PROGRAM) + MUL_LATENCY)
            for k, want in check_reference(v, cfg.edge_r).items():
                assert ctx.get(dut.acc[k]) == want, (n, k)
            await ctx.tick()

    run(dut, bench)


# --------------------------------------------------------------------------------------------------
# dividers


def divider_reference(cfg, size, det, nums, x, y, s, cy):
    """golden.kp.refine's offsets and move rules for one solve: ``(off, big, (nx, ny, ns), border, window)``."""
    frac, T, b = cfg.kp_frac_bits, cfg.refine_threshold_fx, cfg.kp_border
    off = []
    for nk in nums:
        q = (abs(nk) << frac) // abs(det)
        off.append(-q if (nk > 0) != (det < 0) else q)          # trunc(-nk * 2**frac / det)
    big = [abs(o) >= T for o in off]
    step = [(1 if o > 0 else -1) if bg else 0 for o, bg in zip(off, big)]
    nx, ny, ns = x + step[0], y + step[1], s + step[2]
    w, h = size
    border = nx < b or nx > w - 1 - b or ny < b or ny > h - 1 - b or ns < 1 or ns > cfg.dog_count - 2
    return off, big, (nx, ny, ns), border, abs(ny - cy) > cfg.window_rows


def divider_cases(cfg, sizes, rng, count):
    """Random solves: det and numerators anywhere in their ranges, or with quotients near the threshold;
    points near the borders of random octaves."""
    bd, T, frac = kp_widths(cfg), cfg.refine_threshold_fx, cfg.kp_frac_bits
    out = []
    for k in range(count):
        det = rng.choice((-1, 1)) * rng.randint(1, bd["det"] if k % 3 == 0 else 1 << 14)
        nums = []
        for j in range(3):
            if k % 3 == 0:
                nums.append(rng.randint(-bd[f"n{j}"], bd[f"n{j}"]))
            else:       # |q| around T or well below it
                q = rng.choice((T - 1, T, T + 1, T - 2, rng.randint(0, T - 1)))
                nums.append(rng.choice((-1, 1)) * ((q * abs(det)) >> frac) + rng.randint(-1, 1))
        o = rng.randrange(len(sizes))
        w, h = sizes[o]
        b = cfg.kp_border
        x = rng.choice((b, b + 1, w - 1 - b, w - 2 - b, rng.randint(b, w - 1 - b)))
        y = rng.choice((b, b + 1, h - 1 - b, h - 2 - b, rng.randint(b, h - 1 - b)))
        s = rng.randint(1, cfg.dog_count - 2)
        cy = y + rng.choice((-cfg.window_rows, cfg.window_rows, rng.randint(-cfg.window_rows, cfg.window_rows)))
        out.append((o, det, nums, x, y, s, cy))
    return out


@pytest.mark.parametrize("cfg", [CFG2, CFG2.replace(refine_margin=64), CFG2.replace(refine_margin=1),
                                 CFG2.replace(window_rows=2, kp_border=4, kp_frac_bits=10)],
                         ids=["half", "margin64", "margin1", "frac10"])
def test_offset_dividers(cfg):
    """Back-to-back divisions: ``done`` in the ``div_len``-th cycle after ``start``, then the exact offsets
    of every axis below the threshold, which axes move, the move target and its border / window tests,
    all as golden's refinement step computes them."""
    sizes = [cfg.octave_size(o) for o in range(cfg.octaves)]
    dut = OffsetDividers(cfg, sizes)
    _, _, div_len = divider_schedule(cfg)
    rng = random.Random(4)
    cases = divider_cases(cfg, sizes, rng, 80)
    seen = {"exact": 0, "big": 0, "border": 0, "window": 0}

    async def bench(ctx):
        for o, det, nums, x, y, s, cy in cases:
            ctx.set(dut.det, det)
            for j, nk in enumerate(nums):
                ctx.set(getattr(dut, f"n{j}"), nk)
            ctx.set(dut.octave, o)
            ctx.set(dut.x, x)
            ctx.set(dut.y, y)
            ctx.set(dut.scale, s)
            ctx.set(dut.centre_y, cy)
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            ctx.set(dut.det, 0)                       # the inputs are taken at start
            for j in range(3):
                ctx.set(getattr(dut, f"n{j}"), 0)
            for k in range(div_len):
                assert ctx.get(dut.done) == (k == div_len - 1)
                await ctx.tick()
            off, big, target, border, window = divider_reference(cfg, sizes[o], det, nums, x, y, s, cy)
            assert [bool(ctx.get(dut.big[j])) for j in range(3)] == big, (det, nums)
            for j in range(3):
                if not big[j]:
                    assert ctx.get(dut.off[j]) == off[j], (det, nums, j)
                    seen["exact"] += 1
            seen["big"] += any(big)
            if any(big):
                assert (ctx.get(dut.nx), ctx.get(dut.ny), ctx.get(dut.ns)) == target
                step_y = target[1] - y
                assert ctx.get(dut.step_y) == step_y
                assert ctx.get(dut.out_border) == border, (o, target)
                assert ctx.get(dut.out_window) == window, (target, cy)
                seen["window"] += window and not border
                seen["border"] += border

    run(dut, bench)
    assert all(v > 3 for v in seen.values()), seen


# --------------------------------------------------------------------------------------------------
# counters


def counter_events(rng, count):
    """A random sequence of Kp words as event timelines: ``(events per cycle, expected stats)``. Each
    word: border (its accept cycle only), quick (accept, then PRE), tested non-candidate, or candidate
    with 1-3 checks of random lengths and outcomes, with NEXT cycles between them."""
    cyc = []
    exp = {"words_border": 0, "words_noncand": 0, "words_quick": 0, "words_cand": 0, "cycles_border": 0,
           "cycles_noncand": 0, "cycles_cand": 0, "cand_cycles_min": 0xFFFF, "cand_cycles_max": 0,
           "check_cycles_min": 0xFFFF, "check_cycles_max": 0, "outcomes": [0] * len(REASONS)}

    def at(t, **ev):
        while len(cyc) <= t:
            cyc.append({})
        cyc[t].update(ev)

    t = 2
    for _ in range(count):
        kind = rng.choice(("border", "quick", "noncand", "cand", "cand"))
        t0 = t
        at(t0, word=1, border=int(kind == "border"))
        if kind == "border":
            exp["words_border"] += 1
            exp["cycles_border"] += 1
            t = t0 + rng.choice((1, 1, 2))
            continue
        if kind == "quick":
            at(t0 + 1, quick=1)
            end = t0 + 1
            exp["words_quick"] += 1
        elif kind == "noncand":
            end = t0 + rng.randint(3, 12)
            at(end, noncand=1)
        else:
            tc = t0 + rng.randint(3, 12)
            at(tc, cand=1)
            exp["words_cand"] += 1
            tn = tc + 1
            for _ in range(rng.randint(1, 3)):
                te = tn + rng.randint(1, 140)
                reason = rng.randrange(len(REASONS))
                at(tn, check=1)
                at(te, outcome=reason)
                exp["outcomes"][reason] += 1
                c = te - tn + 1
                exp["check_cycles_min"] = min(exp["check_cycles_min"], c)
                exp["check_cycles_max"] = max(exp["check_cycles_max"], c)
                tn = te + 1
            at(tn, check=1, cand_done=1)
            end = tn
        cycles = end - t0 + 1
        if kind == "cand":
            exp["cycles_cand"] += cycles
            exp["cand_cycles_min"] = min(exp["cand_cycles_min"], cycles)
            exp["cand_cycles_max"] = max(exp["cand_cycles_max"], cycles)
        else:
            exp["words_noncand"] += 1
            exp["cycles_noncand"] += cycles
        t = end + rng.choice((1, 1, 3))
    return cyc, exp


EVENTS = ("word", "border", "quick", "noncand", "cand", "cand_done", "check")


def test_counters():
    """A random sequence of 80 words of every class: the statistics equal the model's count of them."""
    dut = KpCounters()
    cyc, exp = counter_events(random.Random(5), 80)
    assert exp["words_cand"] and exp["words_quick"] and exp["words_border"] and all(exp["outcomes"])

    async def bench(ctx):
        assert ctx.get(dut.stats.cand_cycles_min) == 0xFFFF and ctx.get(dut.stats.check_cycles_min) == 0xFFFF
        for ev in cyc + [{}] * 3:
            for name in EVENTS:
                ctx.set(getattr(dut, name), ev.get(name, 0))
            ctx.set(dut.outcome, ev.get("outcome", NO_OUTCOME))
            await ctx.tick()
        for k, want in exp.items():
            got = ([ctx.get(dut.stats.outcomes[j]) for j in range(len(REASONS))] if k == "outcomes"
                   else ctx.get(dut.stats[k]))
            assert got == want, (k, got, want)

    run(dut, bench)


def test_counters_saturate():
    """A check and its word that last 70,000 cycles count 65,535 (16-bit, saturating)."""
    dut = KpCounters()

    async def bench(ctx):
        ctx.set(dut.word, 1)
        await ctx.tick()
        ctx.set(dut.word, 0)
        ctx.set(dut.cand, 1)
        await ctx.tick()
        ctx.set(dut.cand, 0)
        ctx.set(dut.check, 1)
        await ctx.tick()
        ctx.set(dut.check, 0)
        await ctx.tick().repeat(70_000)
        ctx.set(dut.outcome, 0)
        await ctx.tick()
        ctx.set(dut.outcome, NO_OUTCOME)
        ctx.set(dut.check, 1)
        ctx.set(dut.cand_done, 1)
        await ctx.tick()
        ctx.set(dut.check, 0)
        ctx.set(dut.cand_done, 0)
        await ctx.tick().repeat(2)
        st = dut.stats
        assert ctx.get(st.check_cycles_max) == ctx.get(st.check_cycles_min) == 0xFFFF
        assert ctx.get(st.cand_cycles_max) == ctx.get(st.cand_cycles_min) == 0xFFFF
        assert ctx.get(st.cycles_cand) == 0xFFFF and ctx.get(st.words_cand) == 1
        assert ctx.get(st.outcomes[0]) == 1

    run(dut, bench)
