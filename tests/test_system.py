# amaranth: UnusedElaboratable=no
"""The whole design (hdl.top.SiftTop) in cycle simulation against the golden model.

Full 320x240 frames run under Verilator; one small run under pysim is compared with Verilator byte for
byte. Builds are cached by hash (sim/backends/verilator.py), so each configuration is built once per machine.
"""

import json

import cv2
import numpy as np
import pytest
from vcdvcd import VCDVCD

from golden import DEFAULT, SiftConfig
from golden.config import preset
from sim.cli import main
from sim.io import load_frames
from sim.system import compare, golden_frames, run_frames

from .conftest import DATA, PHOTOS, photo
from .test_cli import run_cli

SMALL = SiftConfig(width=64, height=48)
#: Small enough for pysim: 2 octaves, Kp and OriMag clocks close to the pixel clock.
TINY = SiftConfig(width=32, height=24, octaves=2, fifo_depths=(127, 256), kp_border=3,
                  pixel_hz=4e6, kp_hz=48e6, orimag_hz=96e6)


def _write_video(path, frames):
    h, w = frames[0].shape
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (w, h), isColor=False)
    assert vw.isOpened()
    for f in frames:
        vw.write(f)
    vw.release()


def test_video_five_frames_full_size_verilator(tmp_path):
    """Five 320x240 frames of a video (five different photographs) back to back in one Verilator run:
    each equals its own golden run (features and OriMag images), no FIFO overflows at 127/256/512."""
    video = tmp_path / "photos.avi"
    _write_video(video, [photo(n) for n in PHOTOS])
    frames, notes = load_frames([video], DEFAULT.width, DEFAULT.height)
    assert len(frames) == 5 and notes[0]["frames"] == 5
    run = run_frames(frames, DEFAULT, backend="verilator")
    assert run.stop_reason == "done"
    gold = golden_frames(frames, DEFAULT)
    res = compare(run, gold)
    assert all(r["matches_golden"] for r in res), res
    assert all(len(f) >= 12 for f in run.features)
    assert run.fifo_overflow == [False] * 3 and run.fifo_dropped == [0, 0, 0]
    for k in range(5):
        assert all(0 < m <= d for m, d in zip(run.fifo_max[k], DEFAULT.fifo_depths))
    print(f"\nFIFO max per frame {run.fifo_max}; {run.cycles} in {run.sim_s:.1f} s; Kp {run.kp_status}")
    # Kp's cycle accounting equals golden's word classes over the five frames.
    st = [s for g in gold for s in g.kp_stats]
    assert run.kp_status["words_border"] == sum(s.border for s in st)
    assert run.kp_status["words_noncand"] == sum(s.noncandidate for s in st)
    assert run.kp_status["words_quick"] == sum(s.quick for s in st)
    assert run.kp_status["words_cand"] == sum(s.candidate_words for s in st)


def test_paper_preset_full_size_verilator():
    """The paper's arithmetic (``--preset paper``: 8-bit rows, DoG = difference of 8-bit pixels, 5 bits
    unsigned, strict extremum test, move at 0.5) through the whole design: five 320x240 photographs back
    to back under Verilator, each equal to its golden run; the paper's FIFO depths hold."""
    cfg = DEFAULT.replace(**preset("paper"))
    frames = [photo(n) for n in PHOTOS]
    run = run_frames(frames, cfg, backend="verilator")
    res = compare(run, golden_frames(frames, cfg, run))
    assert all(r["matches_golden"] and r["intact"] for r in res), res
    assert all(len(f) >= 12 for f in run.features) and run.fifo_dropped == [0, 0, 0]
    assert all(int(f["moves"].max()) <= 3 for f in run.features)
    assert max(int(abs(f[k]).max()) for f in run.features for k in ("off_x", "off_y", "off_s")) < 128
    print(f"\npaper preset: features {[len(f) for f in run.features]}, FIFO max {run.fifo_max}")


def test_pysim_and_verilator_agree_byte_for_byte(tmp_path):
    """One small whole-system run (two frames) under both backends: identical outputs and cycles."""
    frames = [photo("coffee", (32, 24)), photo("coins", (32, 24))]
    vcd = tmp_path / "tiny.vcd"
    a = run_frames(frames, TINY, backend="verilator")
    b = run_frames(frames, TINY, backend="pysim", vcd=str(vcd))
    assert a.stop_reason == b.stop_reason == "done"
    assert a.cycles == b.cycles
    for k in range(2):
        assert a.features[k].tobytes() == b.features[k].tobytes()
        for o in range(TINY.octaves):
            assert a.orimag[k][o][0].tobytes() == b.orimag[k][o][0].tobytes()
            assert a.orimag[k][o][1].tobytes() == b.orimag[k][o][1].tobytes()
    assert np.array_equal(a.fifo_trace["level"], b.fifo_trace["level"])
    assert a.kp_status == b.kp_status
    assert all(r["matches_golden"] for r in compare(a, golden_frames(frames, TINY)))
    assert vcd.stat().st_size > 10_000 and b"pixel_clk" in vcd.read_bytes()[:200_000]
    print(f"\nverilator {a.cycles_per_s:,.0f} cycles/s, pysim {b.cycles_per_s:,.0f} cycles/s, "
          f"ratio {a.cycles_per_s / b.cycles_per_s:,.0f}x")


def test_overflow_is_flagged_counted_and_the_next_frame_recovers(tmp_path):
    """Depths 2/2/2 on a busy texture, from the camera (a source that cannot wait): sticky flags and drop
    counts in the report. Then 5-word FIFOs at a 1 MHz pixel clock: the brick texture's candidates hold
    Kp long enough for octave 0's FIFO to overflow, the smoother photograph after it does not; the
    damaged frame's features are exactly golden's for the DoG words that reached Kp (its FIFO counted
    them), and there are some; the next frame equals golden (Kp at the paper's 50 MHz)."""
    cfg = SMALL.replace(fifo_depths=(5, 5, 5), pixel_hz=1e6, kp_hz=50e6)
    frames = [photo("brick", (64, 48)), photo("astronaut", (64, 48))]
    out = tmp_path / "fifo.json"
    assert main(["fifo", str(DATA / "brick.png"), str(DATA / "coffee.png"), "--depths", "2,2,2",
                 "--set", "width=64", "--set", "height=48", "--json", str(out),
                 "--plot", str(tmp_path / "fifo.png")]) == 0
    rep = json.loads(out.read_text())
    assert rep["depths"] == [2, 2, 2] and len(rep["frames"]) == 2
    assert any(rep["frames"][0]["overflows"]) and any(rep["dropped"]) and any(rep["overflow"])
    assert max(rep["max_occupancy"]) <= 2 and rep["frames"][0]["camera_overruns"] == 0
    # per-frame counts (the FIFO's own, cleared at each frame) add up to the totals since reset
    lost = rep["losses"]["fifo_words"]
    assert [sum(fr[o] for fr in lost["frames"]) for o in range(3)] == lost["total"] == rep["dropped"]
    assert rep["losses"]["unaccounted"] == [] and not rep["frames"][0]["intact"]
    assert (tmp_path / "fifo.png").exists()
    run = run_frames(frames, cfg)
    assert run.stop_reason == "done" and run.camera_lost == [0, 0]
    assert run.fifo_drop[0][0] > 0 and run.fifo_drop[1] == [0, 0, 0]
    full = [len(g.features) for g in golden_frames(frames, cfg)]
    gold = golden_frames(frames, cfg, run)
    res = compare(run, gold)
    assert all(r["matches_golden"] for r in res), res
    assert not res[0]["intact"] and 0 < len(run.features[0]) < full[0]
    assert res[0]["losses"]["fifo_words"][0] == run.fifo_drop[0][0] and run.fps_measured is not None
    assert res[1]["intact"] and len(run.features[1]) == full[1] > 0


def test_simulate_cli_json_check_and_plot(tmp_path, capsys):
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    args = ["simulate", str(DATA / "camera.png"), str(DATA / "coins.png"), "--check", "--json", str(out),
            "--plot", str(png), "--set", "width=64", "--set", "height=48"]
    assert main(args) == 0
    rep = json.loads(out.read_text())
    assert rep["backend"] == "verilator" and rep["width"] == 64 and len(rep["frames"]) == 2
    for fr in rep["frames"]:
        assert {"features", "fifo_max_occupancy", "fifo_overflows", "cycles", "matches_golden"} <= set(fr)
        assert fr["matches_golden"] is True and fr["fifo_overflows"] == [0, 0, 0]
        assert set(fr["cycles"]) == {"pixel", "kp", "orimag"}
        assert all("orientation_deg" in f for f in fr["features"])
    assert rep["sim_cycles_per_s"] > 0 and png.exists()
    assert "resized to 64x48" in capsys.readouterr().out


@pytest.mark.parametrize("case", ["bad video", "zero frames", "unknown backend", "unwritable vcd", "bad depths"])
def test_simulate_bad_input(tmp_path, case):
    bad = tmp_path / "broken.avi"
    bad.write_bytes(b"not a video at all" * 100)
    out = tmp_path / "o.json"
    argv, needle = {
        "bad video": (["simulate", bad], "video"),
        "zero frames": (["simulate", "--frames", "0"], "--frames: must be an integer >= 1"),
        "unknown backend": (["simulate", "--backend", "icarus"], "unknown backend"),
        "unwritable vcd": (["simulate", "--vcd", tmp_path / "missing" / "x.vcd"], "does not exist"),
        "bad depths": (["fifo", "--depths", "127,0"], "--depths"),
    }[case]
    rc, _, err = run_cli(*argv, "--json", out)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc != 0 and "Traceback" not in err
    assert len(lines) == 1 and lines[0].startswith("siftrtl: error:") and needle in lines[0], err
    assert not out.exists()


def test_odd_size_and_special_frames_equal_golden():
    """The whole system on a frame size that is no multiple of 8 (70x50: octaves 70x50, 35x25, 18x13) and
    on frames that stress its arithmetic and its border logic: black, white, a checkerboard, uniform
    noise, a photograph. Constant frames have no feature; every frame equals golden."""
    cfg = SiftConfig(width=70, height=50)
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:50, 0:70]
    frames = [np.zeros((50, 70), np.uint8), np.full((50, 70), 255, np.uint8),
              np.where(((xx // 3) + (yy // 3)) % 2 == 0, 20, 235).astype(np.uint8),
              rng.integers(0, 256, (50, 70), dtype=np.uint8), photo("coffee", (70, 50))]
    run = run_frames(frames, cfg)
    res = compare(run, golden_frames(frames, cfg, run))
    assert all(r["matches_golden"] and r["intact"] for r in res), res
    assert len(run.features[0]) == len(run.features[1]) == 0
    assert len(run.features[3]) > 0 and len(run.features[4]) > 0


@pytest.mark.parametrize("overrides", [{"dog_signed": False, "dog_bits": 5},
                                       {"dog_frac_bits": 0, "row_frac_bits": 0, "dog_round_bits": 0},
                                       {"fifo_depths": (40, 80, 160)}],
                         ids=["unsigned5", "rows8-lsb1", "depths"])
def test_configuration_variants_at_system_level(overrides):
    """--set variants through the whole design, not only through the block they touch."""
    cfg = SMALL.replace(**overrides)
    frames = [photo("coffee", (64, 48)), photo("coins", (64, 48))]
    run = run_frames(frames, cfg)
    res = compare(run, golden_frames(frames, cfg, run))
    assert all(r["matches_golden"] and r["intact"] for r in res), res
    assert sum(len(f) for f in run.features) > 0


def test_pysim_equals_verilator_at_64x48_three_octaves():
    """pysim and Verilator byte for byte on a configuration that is not the tiny one: 64x48, 3 octaves
    (clocks close together so that pysim's run stays short)."""
    cfg = SMALL.replace(pixel_hz=4e6, kp_hz=48e6, orimag_hz=96e6)
    frames = [photo("camera", (64, 48))]
    a = run_frames(frames, cfg, backend="verilator")
    b = run_frames(frames, cfg, backend="pysim")
    assert a.cycles == b.cycles and a.kp_status == b.kp_status
    assert a.features[0].tobytes() == b.features[0].tobytes() and len(a.features[0]) > 0
    for o in range(3):
        for k in range(2):
            assert a.orimag[0][o][k].tobytes() == b.orimag[0][o][k].tobytes()
    assert np.array_equal(a.fifo_trace["level"], b.fifo_trace["level"])
    assert all(r["matches_golden"] for r in compare(a, golden_frames(frames, cfg, a)))


def test_simulate_vcd_is_a_real_waveform(tmp_path):
    """``simulate --vcd`` writes a VCD that a VCD parser reads: the three clocks at their configured
    periods, and the camera's valid high for exactly one pixel clock per pixel of the frame: a line's
    pixels on consecutive clocks, nothing in the blanking, never held."""
    vcd = tmp_path / "w.vcd"
    args = ["simulate", str(DATA / "coins.png"), "--vcd", str(vcd), "--set", "width=32", "--set", "height=24",
            "--set", "octaves=2", "--set", "fifo_depths=127,256", "--set", "kp_border=3",
            "--set", "pixel_hz=4e6", "--set", "kp_hz=48e6", "--set", "orimag_hz=96e6"]
    assert main(args) == 0
    v = VCDVCD(str(vcd))
    names = {s.split(".")[-1]: s for s in v.signals}
    fs = {"pixel_clk": 250_000_000, "kp_clk": 20_833_333, "orimag_clk": 10_416_666}   # periods in fs
    for clk, period in fs.items():
        tv = v[names[clk]].tv
        rises = [t for t, val in tv if val == "1"]
        assert len(rises) > 10 and abs((rises[-1] - rises[0]) / (len(rises) - 1) - period) < period * 1e-3, clk
    valid = v[names["camera__valid"]].tv
    edges = [(t, val) for t, val in valid if val in "01"]
    spans = [(t0, t1) for (t0, a), (t1, _) in zip(edges, edges[1:]) if a == "1"]
    assert len(spans) == 24                                              # one burst per line
    assert all(round((t1 - t0) / fs["pixel_clk"]) == 32 for t0, t1 in spans)   # the line's 32 pixels
