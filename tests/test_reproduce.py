"""``siftrtl reproduce --quick`` and tiny ``siftrtl sweep`` runs (Verilator; builds: 64x48 default depths,
320x240 default, 64x48 with 8-word FIFOs)."""

import json

import numpy as np
import pytest

from golden.config import DEFAULT, preset
from golden.descriptor import DESCRIPTOR_PRESETS, DescriptorParams
from sim.cli import main
from sim.experiments.evaluate import evaluate

STABLE_KEYS = ("fifo_max_occupancy", "kp_cycles", "cordic_cycles_per_pixel", "correct_match_rate",
               "opencv_correct_match_rate", "correct_matches", "opencv_correct_matches", "fps", "camera_overruns",
               "paper", "paper_published")


def test_reproduce_quick(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "QUICK RUN" in md and "Table I" in md
    r = json.loads((out / "report.json").read_text())
    for k in STABLE_KEYS:
        assert k in r, k
    assert r["quick"] is True
    assert len(r["fifo_max_occupancy"]) == 3 and all(v > 0 for v in r["fifo_max_occupancy"])
    assert r["fifo_dropped"] == [0, 0, 0]
    kp = r["kp_cycles"]
    assert kp["border"] == 1 and 2 < kp["noncandidate"] < 12
    assert 0 < kp["stability_min"] <= kp["stability_max"] <= kp["stability_max_design"]
    assert r["cordic_cycles_per_pixel"] == 21
    # the accuracy figures are the evaluation of the quick subset (recomputed here), at every ratio, for the
    # default and, under "paper", for the paper preset (its arithmetic and its descriptor)
    sub = dict(images=["coffee", "camera"], transforms=["rot30", "scale0.8"], progress=False)
    ev = evaluate("dev", **sub)["average"]
    evp = evaluate("dev", cfg=DEFAULT.replace(**preset("paper")),
                   params=DescriptorParams(**DESCRIPTOR_PRESETS["paper"]), **sub)["average"]
    assert list(r["correct_match_rate"]) == ["0.6", "0.7", "0.8"]
    for ratio in ("0.6", "0.7", "0.8"):
        for rep, e in ((r, ev), (r["paper"], evp)):
            assert rep["correct_match_rate"][ratio] == e["golden"]["by_ratio"][ratio]["rate"]
            assert rep["opencv_correct_match_rate"][ratio] == e["opencv"]["by_ratio"][ratio]["rate"]
            assert rep["correct_matches"][ratio] == e["golden"]["by_ratio"][ratio]["correct"]
            assert rep["opencv_correct_matches"][ratio] == e["opencv"]["by_ratio"][ratio]["correct"]
    assert r["correct_matches"]["0.8"] > r["paper"]["correct_matches"]["0.8"] > 0
    # the paper preset's column: the whole design under Verilator on the same frames
    pp = r["paper"]
    assert pp["rtl_equals_golden_all"] is True and pp["fifo_dropped"] == [0, 0, 0]
    assert len(pp["fifo_max_occupancy"]) == 3 and pp["kp_cycles"]["stability_max_design"] == 134
    assert kp["stability_max_design"] == 138
    # measured with the camera's timing, not fitted: the sensor's 30 frames/s, nothing lost
    t = r["throughput"]["320x240"]
    assert abs(r["fps"]["320x240"] - 30.0) < 1e-6 and r["camera_overruns"]["320x240"] == 0 and t["realtime"]
    assert t["pixel_hz"] == 576 * 278 * 30 and r["fps"]["640x480"] is None     # quick: no 640x480
    assert r["rtl_equals_golden_all"] is True
    # the side-by-side table puts the paper's figures next to the measured ones
    assert f"| 11 / 28 / 50 | {' / '.join(map(str, r['fifo_max_occupancy']))} (depths 127 / 256 / 512) |" in md
    # signed 9-bit DoG finds more features than unsigned 5-bit (Fig. 5)
    acc = r["accuracy"]
    assert (acc["fig5: 9-bit signed"]["golden"]["features_per_frame"]
            > acc["fig5: 5-bit unsigned"]["golden"]["features_per_frame"])
    assert "| paper preset | golden | 0.8 |" in md
    # the feature camera's row: descriptors made on chip, every one golden's, none dropped
    d = r["descriptors_hw"]["photographs"]
    assert d["rtl_equals_golden"] and d["emitted_equal_golden"] and d["dropped_full"] == d["dropped_late"] == 0
    assert d["descriptors_per_s"] == pytest.approx(np.mean(d["descriptors_per_frame"]) * d["fps"])
    assert d["nios_ii_descriptors_per_s"] == pytest.approx(1 / 11.7e-3)
    assert "## Descriptors in hardware" in md
    for png in ("fifo.png", "matches.png", "dog_octave0.png", "ablations.png"):
        assert (out / png).stat().st_size > 1000


def test_sweep_fifo_depth_tiny(tmp_path):
    out = tmp_path / "sw"
    assert main(["sweep", "fifo-depth", "--depths", "127:256:512,8", "--size", "64x48", "--pixel-hz", "2304000",
                 "--out", str(out)]) == 0
    r = json.loads((out / "sweep_fifo_depth.json").read_text())
    assert [p["depths"] for p in r["points"]] == [[127, 256, 512], [8, 8, 8]]
    assert len(r["frames"]) == 8 and r["worst_image"] in r["per_image_need"]
    big, small = r["points"]
    assert big["dropped"] == [0, 0, 0] and not any(big["overflow"])
    assert all(m <= 8 for m in small["max_occupancy"])
    assert r["reference_depths"] == [127, 256, 512]
    assert sum(r["worst_need"]) >= sum(r["photo_need"])
    assert (out / "sweep_fifo_depth.png").stat().st_size > 1000


def test_sweep_dog_bits_tiny(tmp_path):
    out = tmp_path / "sb"
    assert main(["sweep", "dog-bits", "--bits", "5,s9", "--quick", "--size", "64x48", "--out", str(out)]) == 0
    r = json.loads((out / "sweep_dog_bits.json").read_text())
    assert [(p["bits"], p["signed"]) for p in r["points"]] == [(5, False), (9, True)]
    for p in r["points"]:
        assert 0.0 <= p["correct_rate"] <= 1.0 and p["features_per_frame"] > 0
    assert (out / "sweep_dog_bits.png").stat().st_size > 1000


@pytest.mark.parametrize("argv, needle", [
    (["reproduce", "--out", "{file}/sub"], "--out"),
    (["reproduce", "--quick", "--workers", "0", "--out", "{tmp}/o"], "--workers"),
    (["sweep", "fifo-depth", "--depths", "12,x", "--out", "{tmp}/o"], "--depths"),
    (["sweep", "fifo-depth", "--depths", "1:2", "--out", "{tmp}/o"], "--depths"),
    (["sweep", "dog-bits", "--workers", "-1", "--out", "{tmp}/o"], "--workers"),
    (["sweep", "dog-bits", "--bits", "12", "--out", "{tmp}/o"], "--bits"),
])
def test_bad_input(tmp_path, capsys, argv, needle):
    f = tmp_path / "afile"
    f.write_text("x")
    argv = [a.format(file=f, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("siftrtl: error:") and needle in err[0], err
