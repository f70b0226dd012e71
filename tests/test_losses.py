# amaranth: UnusedElaboratable=no
"""Nothing lost silently: per-frame loss counters, ``intact`` and ``--check``, the pre-flight budgets, the
frame rate that is measured, and features emitted twice.

The counters' own behaviour is checked at block level under pysim (the FIFO's per-frame count against
a total that saturates); the rest on the functions that turn a run into a report, with runs made here.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from amaranth.sim import Simulator

from golden.config import DEFAULT, SiftConfig, preset
from golden.descriptor_int import descriptor_records
from golden.descriptor_params import DEFAULT_PARAMS
from golden.features import DESCRIPTOR_DTYPE, FEATURE_DTYPE, sort_descriptors
from golden.match import distinct
from golden.pipeline import run as golden_run
from hdl.kp.fifo import KpFifo
from sim.cli import commands
from sim.io import dense_texture
from sim.system import compare, golden_frames, intact, preflight, run_frames, saturated, suggestion
from sim.system.driver import SystemRun, instance_ranks, undescribed
from tests.conftest import needs_verilator, photo
from tests.test_hdl_kpfifo import FifoTop, word


def test_fifo_counts_each_frame_whole_while_its_total_saturates():
    """A 2-word FIFO that nobody reads, its total only 4 bits wide: three frames of 40 words each drop
    38, 40 and 40 (the first frame fills the FIFO; later ``first`` words find it full). The per-frame
    count ``dropped_frame`` gives each frame's figure exactly, though the total stops at 15; a
    difference of totals (what the reports used) would say 15, 0, 0."""
    dut = KpFifo(DEFAULT, 2, count_bits=4)
    sim = Simulator(FifoTop(dut))
    sim.add_clock(1e-8, domain="pixel")
    sim.add_clock(0.3e-8, domain="kp")
    seen = []

    async def writer(ctx):
        for f in range(3):
            for k in range(40):
                ctx.set(dut.i.payload, word(k, first=int(k == 0)))
                ctx.set(dut.i.valid, 1)
                await ctx.tick("pixel")
            ctx.set(dut.i.valid, 0)
            for _ in range(8):
                await ctx.tick("pixel")
            seen.append((ctx.get(dut.monitor.dropped_frame), ctx.get(dut.monitor.dropped),
                         ctx.get(dut.monitor.frames)))

    sim.add_testbench(writer)
    sim.run()
    assert [s[0] for s in seen] == [38, 40, 40]
    assert [s[1] for s in seen] == [15, 15, 15] and [s[2] for s in seen] == [1, 2, 3]


def _run(**kw):
    """A stand-in for a SystemRun with the fields the loss reports read."""
    base = dict(cfg=SiftConfig(width=64, height=48), n_frames=2, camera_lost=[0, 0], camera_lost_total=0,
                kp_words=[[64 * 48, 32 * 24, 16 * 12]] * 2, fifo_drop=[[0, 0, 0], [0, 0, 0]],
                fifo_dropped=[0, 0, 0], desc_lost=None, desc_status=None, first_frame=0)
    base.update(kw)
    return types.SimpleNamespace(**base)


def test_intact_and_the_counters_that_do_not_add_up():
    ok = _run()
    assert intact(ok, 0) and intact(ok, 1) and saturated(ok) == []
    lossy = _run(fifo_drop=[[0, 0, 0], [3, 0, 0]], fifo_dropped=[3, 0, 0],
                 kp_words=[[64 * 48, 32 * 24, 16 * 12], [64 * 48 - 3, 32 * 24, 16 * 12]])
    assert intact(lossy, 0) and not intact(lossy, 1) and saturated(lossy) == []
    # a total above the frames' sum: a loss no frame was charged with
    hidden = _run(fifo_dropped=[5, 0, 0])
    assert intact(hidden, 0) and saturated(hidden) == ["FIFO 0 dropped: frames add up to 0, the counter says 5"]
    assert saturated(_run(fifo_dropped=[2 ** 32 - 1, 0, 0])) == ["FIFO 0 dropped"]
    # the engine: a feature left without its descriptors makes the frame damaged
    eng = _run(desc_lost=[0, 1], desc_status={"dropped_full": 0, "dropped_late": 1})
    assert intact(eng, 0) and not intact(eng, 1) and saturated(eng) == []
    assert saturated(_run(desc_lost=[0, 0], desc_status={"dropped_full": 2, "dropped_late": 0})) \
        == ["descriptor engine: frames add up to 0 features undescribed, its counters say 2 dropped"]


def test_check_fails_a_damaged_frame_unless_loss_is_allowed(capsys):
    args = types.SimpleNamespace(check=True, allow_loss=False)
    good = [{"matches_golden": True}] * 2
    clean = {"frames_damaged": [], "unaccounted": []}
    lossy = {"frames_damaged": [1], "unaccounted": []}
    assert commands._check_status(args, good, clean, None) == 0
    assert commands._check_status(args, good, lossy, "pre-flight: x: use --preset vga") == 1
    assert "1 of 2 frame(s) damaged" in capsys.readouterr().err
    assert commands._check_status(args, [{"matches_golden": False}, good[0]], clean, None) == 1
    assert commands._check_status(args, good, {"frames_damaged": [], "unaccounted": ["FIFO 0"]}, None) == 1
    args.allow_loss = True
    assert commands._check_status(args, good, lossy, None) == 0


def test_preflight_names_the_preset_that_keeps_up():
    """640x480 at the default clocks: one CORDIC module takes 4.76 M pixels/s of octave 0's 9.8 M; the
    vga preset's three keep up, and so does the default at 320x240."""
    vga_default = SiftConfig(width=640, height=480)
    why = preflight(vga_default)
    assert len(why) == 1 and why[0].startswith("CORDIC group 0")
    assert suggestion(vga_default) == "use --preset vga"
    assert preflight(SiftConfig(**preset("vga"))) == [] and preflight(DEFAULT) == []
    slow = DEFAULT.replace(kp_hz=1e6)
    assert any(w.startswith("Kp core 0") for w in preflight(slow))
    assert "kp_hz above" in suggestion(slow)


def test_fps_of_a_lone_frame_is_not_measured():
    r = SystemRun.__new__(SystemRun)
    r.cfg, r.frame_cycles = DEFAULT, 0.0
    assert r.fps_measured is None and r.fps is None and r.fps_sensor == pytest.approx(30.0)
    r.frame_cycles = DEFAULT.frame_clocks / 2
    assert r.fps_measured == pytest.approx(60.0)


def _feat(**kw):
    f = np.zeros(1, FEATURE_DTYPE)
    for k, v in kw.items():
        f[k] = v
    return f


def test_twins_each_get_their_own_descriptors():
    """Kp emits the same feature twice (two candidates refined to one point): the engine describes both,
    each instance restarts at rank 0, and each feature record gets one instance's descriptors."""
    assert instance_ranks(["a", "a", "a", "a", "b"], [1, 2, 1, 2, 1]) == [0, 1, 0, 1, 0]
    feats = np.concatenate([_feat(x=5, y=6, octave=0, scale=1)] * 2)
    desc = np.zeros(4, DESCRIPTOR_DTYPE)
    for k in ("x", "y", "scale"):
        desc[k] = feats[0][k]
    desc["rank"] = [0, 0, 1, 1]
    desc["theta"] = [100, 100, 200, 200]
    desc["desc"][:, 0] = [1, 1, 2, 2]
    recs = [{}, {}]
    commands.hardware_descriptors(recs, feats, desc)
    assert [r["theta"] for r in recs] == [100, 100]
    assert [len(r["extra_descriptors"]) for r in recs] == [1, 1]
    # matching keeps one of them: otherwise each is the other's second neighbour at distance 0
    twins = desc.copy()
    twins["moves"] = [0, 2, 0, 2]
    kept = sort_descriptors(twins)[distinct(sort_descriptors(twins))]
    assert list(kept["moves"]) == [0, 0] and list(kept["rank"]) == [0, 1]


def test_undescribed_counts_each_feature_without_every_descriptor():
    """Golden's features of a photograph and their records: all of them leave nothing undescribed;
    without one feature's records, or only without a feature's extra orientation (the engine can drop
    a feature late after its first descriptor), that feature counts; a twin counts twice."""
    g = golden_run(photo("coffee", (DEFAULT.width, DEFAULT.height)), DEFAULT)
    feats = g.features
    recs = descriptor_records(g.orimag, feats, DEFAULT)
    assert undescribed(g.orimag, feats, recs, DEFAULT, DEFAULT_PARAMS) == 0
    assert undescribed(g.orimag, feats, recs[:0], DEFAULT, DEFAULT_PARAMS) == len(feats)
    extra = recs[recs["rank"] == 1][0]
    same = np.ones(len(recs), bool)
    for k in FEATURE_DTYPE.names:
        same &= recs[k] == extra[k]
    assert same.sum() >= 2                                  # the dominant and the extra one
    assert undescribed(g.orimag, feats, recs[~same], DEFAULT, DEFAULT_PARAMS) == 1
    assert undescribed(g.orimag, feats, recs[~(same & (recs["rank"] == 1))], DEFAULT, DEFAULT_PARAMS) == 1
    twice = np.concatenate([feats, feats[:1]])
    assert undescribed(g.orimag, twice, recs, DEFAULT, DEFAULT_PARAMS) == 1


def test_engine_drops_are_counted_losses_not_differences():
    """A descriptor engine with one-place queues on a dense 64x48 frame drops features (queue full):
    the frame is damaged and the drops are counted per frame and in total, yet every descriptor the
    hardware emitted is golden's for its feature, so the comparison says it matches."""
    needs_verilator()
    cfg = SiftConfig(width=64, height=48, desc_queue_depth=1)
    frames = [dense_texture(64, 48, seed=s) for s in (1, 2)]
    run = run_frames(frames, cfg, descriptors=True)
    assert run.stop_reason == "done"
    st = run.desc_status
    assert st["dropped_full"] > 0 and sum(run.desc_lost) == st["dropped_full"] + st["dropped_late"]
    assert saturated(run) == [] and not intact(run, 0)
    checks = compare(run, golden_frames(frames, cfg, run))
    assert all(c["matches_golden"] and c["descriptors"] for c in checks), [c["detail"] for c in checks]
    assert checks[0]["losses"]["features_undescribed"] == run.desc_lost[0] > 0
