"""The command line as a user runs it: outputs, JSON keys, and one-line errors for bad input."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from golden import descriptor_int as gd
from golden.config import DEFAULT
from golden.pipeline import run
from sim.cli import main
from sim.io import SAMPLE, load_image

from .conftest import needs_verilator


def run_cli(*args):
    """Run ``siftrtl`` in a subprocess (like a user); returns (rc, stdout, stderr)."""
    p = subprocess.run([sys.executable, "-m", "sim.cli", *map(str, args)], capture_output=True, text=True,
                       timeout=600)
    return p.returncode, p.stdout, p.stderr


def test_golden_json_and_plot(tmp_path):
    out, png = tmp_path / "g.json", tmp_path / "g.png"
    assert main(["golden", str(SAMPLE), "--json", str(out), "--plot", str(png)]) == 0
    rep = json.loads(out.read_text())
    assert rep["width"] == 320 and rep["height"] == 240 and rep["backend"] == "golden"
    fr = rep["frames"][0]
    assert {"features", "fifo_max_occupancy", "fifo_overflows", "cycles", "matches_golden"} <= set(fr)
    assert len(fr["features"]) >= 12
    assert len(fr["dog_stats"]) == 3 and all(0 < d["p99"] <= DEFAULT.dog_max for d in fr["dog_stats"])
    f = fr["features"][0]
    assert {"x", "y", "octave", "scale", "orientation_deg"} <= set(f)
    assert 0 <= f["x"] < 320 and 0 <= f["y"] < 240
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_golden_default_input_and_resize(tmp_path, capsys):
    big = tmp_path / "big.png"
    cv2.imwrite(str(big), cv2.resize(cv2.imread(str(SAMPLE)), (640, 480)))
    out = tmp_path / "r.json"
    assert main(["golden", str(big), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["resized"] is True
    assert "resized to 320x240" in capsys.readouterr().out
    assert main(["golden"]) == 0


def _bad_inputs(tmp_path):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1), np.uint8))
    txt = tmp_path / "not_image.png"
    txt.write_text("hello")
    hom = tmp_path / "bad_h.txt"
    hom.write_text("1 0 0\n0 1\n")
    return {
        "missing": (["golden", tmp_path / "nope.png"], "no such file"),
        "not an image": (["golden", txt], "not an image"),
        "1 pixel": (["golden", tiny], "too small"),
        "bad homography": (["match", SAMPLE, SAMPLE, "--homography", hom], "bad_h.txt"),
        "missing homography": (["match", SAMPLE, SAMPLE, "--homography", tmp_path / "no_h.txt"], "no_h.txt"),
        "bad parameter": (["golden", "--set", "fifo_depths=0,1,2"], "depth must be >= 1"),
        "unknown parameter": (["golden", "--set", "bogus=1"], "unknown parameter"),
        "sigma": (["golden", "--set", "sigma0=3"], "cannot hold"),
        "unwritable json": (["golden", "--json", tmp_path / "no" / "dir" / "x.json"], "does not exist"),
        "dog fraction bits": (["golden", "--set", "dog_frac_bits=9"], "dog_frac_bits must be"),
        "descriptor parameter": (["evaluate", "--param", "clamp=lots"], "cannot read 'lots'"),
        "unknown descriptor parameter": (["evaluate", "--param", "bogus=1"], "unknown descriptor parameter"),
        "evaluate image": (["evaluate", "--images", "nope"], "not an image of the dev set"),
        "evaluate test image": (["evaluate", "--set-name", "test", "--images", "coffee"],
                                "not an image of the test set"),
        "evaluate ratio": (["evaluate", "--ratio", "1.5"], "--ratio: must be a number in (0, 1)"),
        "evaluate unwritable plot": (["evaluate", "--plot", tmp_path / "no" / "e.png"], "does not exist"),
        "unknown preset": (["golden", "--preset", "fast"], "unknown preset"),
        # every subcommand that reads an input file or writes an output
        "fifo missing input": (["fifo", tmp_path / "nope.avi"], "no such file"),
        "fifo not an image": (["fifo", txt], "not an image"),
        "fifo unwritable plot": (["fifo", "--plot", tmp_path / "no" / "f.png"], "does not exist"),
        "simulate missing input": (["simulate", tmp_path / "nope.png"], "no such file"),
        "simulate 1 pixel": (["simulate", tiny], "too small"),
        "simulate unwritable plot": (["simulate", "--plot", tmp_path / "no" / "s.png"], "does not exist"),
        "match missing image": (["match", tmp_path / "nope.png", SAMPLE], "no such file"),
        "match not an image": (["match", SAMPLE, txt], "not an image"),
        "match unwritable plot": (["match", SAMPLE, SAMPLE, "--plot", tmp_path / "no" / "m.png"], "does not exist"),
        "bench golden missing": (["bench", "golden", tmp_path / "nope.png"], "no such file"),
        "bench golden unwritable": (["bench", "golden", "--json", tmp_path / "no" / "b.json"], "does not exist"),
        "bench sim missing": (["bench", "sim", tmp_path / "nope.png"], "no such file"),
        "bench sim unwritable": (["bench", "sim", "--json", tmp_path / "no" / "b.json"], "does not exist"),
        "verilog unwritable": (["verilog", "--block", "arbiter", "-o", tmp_path / "no" / "x.v"], "does not exist"),
        "synth out is a file": (["synth", "--block", "arbiter", "--out", txt], "not a directory"),
        "synth bad block": (["synth", "--block", "nope", "--out", tmp_path / "s"], "unknown block"),
        "descriptors window too small": (["simulate", "--descriptors", "--set", "desc_window_rows=32"],
                                         "--descriptors: desc_window_rows (32) must hold"),
        "descriptors window not a power of two": (["simulate", "--descriptors", "--set", "desc_window_rows=48"],
                                                  "desc_window_rows must be a power of two"),
        "match rtl backend": (["match", SAMPLE, SAMPLE, "--rtl", "--backend", "spice"], "unknown backend 'spice'"),
    }


BAD_CASES = ["missing", "not an image", "1 pixel", "bad homography", "missing homography", "bad parameter",
             "unknown parameter", "sigma", "unwritable json", "dog fraction bits", "descriptor parameter",
             "unknown descriptor parameter", "evaluate image", "evaluate test image", "evaluate ratio",
             "evaluate unwritable plot", "unknown preset",
             "fifo missing input", "fifo not an image", "fifo unwritable plot", "simulate missing input",
             "simulate 1 pixel", "simulate unwritable plot", "match missing image", "match not an image",
             "match unwritable plot", "bench golden missing", "bench golden unwritable", "bench sim missing",
             "bench sim unwritable", "verilog unwritable", "synth out is a file", "synth bad block",
             "descriptors window too small", "descriptors window not a power of two", "match rtl backend"]


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_one_line_error_no_traceback(tmp_path, case):
    argv, needle = _bad_inputs(tmp_path)[case]
    out = tmp_path / "out.json"
    takes_json = argv[0] not in ("verilog", "synth")
    before = set(tmp_path.rglob("*"))
    rc, stdout, stderr = run_cli(*argv, *(["--json", out] if takes_json and "--json" not in map(str, argv) else []))
    assert rc != 0
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("siftrtl: error:") and needle in lines[0], stderr
    assert not out.exists()
    assert set(tmp_path.rglob("*")) == before     # nothing written, no temporary left behind


def rotated_pair(tmp_path, degrees):
    """The sample photograph and its rotation about the centre, as files, with the homography file:
    ``(a, b, path_a, path_b, path_h)``."""
    a = cv2.imread(str(SAMPLE), 0)
    M = cv2.getRotationMatrix2D((160, 120), degrees, 1.0)
    b = cv2.warpAffine(a, M, (320, 240))
    pa, pb, hp = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "h.txt"
    cv2.imwrite(str(pa), a)
    cv2.imwrite(str(pb), b)
    np.savetxt(hp, np.vstack([M, [0, 0, 1]]))
    return a, b, pa, pb, hp


def test_match_with_homography(tmp_path):
    _, _, pa, pb, hp = rotated_pair(tmp_path, 30)
    out, png = tmp_path / "m.json", tmp_path / "m.png"
    assert main(["match", str(pa), str(pb), "--homography", str(hp), "--json", str(out), "--plot", str(png)]) == 0
    rep = json.loads(out.read_text())
    assert {"features_a", "features_b", "matches", "correct", "correct_rate", "pairs"} <= set(rep)
    assert rep["matches"] == len(rep["pairs"]) > 10
    assert rep["correct_rate"] > 0.8
    assert png.exists()


def test_evaluate_images_and_param(tmp_path, capsys):
    """``evaluate --images`` restricts the photographs, ``--param`` reaches the descriptor stage, ``--ratio``
    chooses the ratios, ``--plot`` draws them; the table puts golden and OpenCV at the same ratio."""
    out, png = tmp_path / "e.json", tmp_path / "e.png"
    assert main(["evaluate", "--quick", "--images", "coins", "--param", "clamp=0.1", "--ratio", "0.7",
                 "--json", str(out), "--plot", str(png)]) == 0
    rep = json.loads(out.read_text())
    assert {p["image"] for p in rep["pairs"]} == {"coins"} and rep["settings"]["params"]["clamp"] == 0.1
    assert len(rep["pairs"]) == 2 and rep["average"]["golden"]["by_ratio"]["0.7"]["matches"] > 0
    assert list(rep["average"]["opencv"]["by_ratio"]) == ["0.7"] and png.stat().st_size > 1000
    text = capsys.readouterr().out
    assert "| golden | 0.7 |" in text and "| OpenCV | 0.7 |" in text
    # the descriptor parameter does reach the descriptors: another clamp, other matches
    out2 = tmp_path / "e2.json"
    assert main(["evaluate", "--quick", "--images", "coins", "--param", "clamp=0.3", "--ratio", "0.7",
                 "--json", str(out2)]) == 0
    rep2 = json.loads(out2.read_text())
    assert rep2["average"]["golden"]["by_ratio"] != rep["average"]["golden"]["by_ratio"]
    assert rep2["average"]["opencv"] == rep["average"]["opencv"]


def test_simulate_descriptors_json(tmp_path, capsys):
    """``simulate --descriptors --check``: every feature of the JSON carries the hardware's orientation
    and 128 bytes, and they are golden.descriptor_int's (recomputed here from golden's own run)."""
    needs_verilator()
    out = tmp_path / "s.json"
    assert main(["simulate", "--descriptors", "--check", "--json", str(out)]) == 0
    assert "descriptor engine:" in capsys.readouterr().out
    rep = json.loads(out.read_text())
    feats = rep["frames"][0]["features"]
    img, _ = load_image(str(SAMPLE), DEFAULT.width, DEFAULT.height)
    g = run(img, DEFAULT)
    want = gd.descriptor_records(g.orimag, g.features, DEFAULT)
    got = {}
    for f in feats:
        key = (f["octave"], f["y_octave"], f["x_octave"], f["scale"], f["off_x"], f["off_y"], f["off_s"],
               f["contrast"], f["moves"])
        got.setdefault(key, []).append((f["theta"], f["descriptor"]))
        for d in f.get("extra_descriptors", []):
            got[key].append((None, d))
        assert len(f["descriptor"]) == 128 and f["orientation"] == pytest.approx(f["theta"] * 360 / 65536, abs=1e-3)
    for w in want:
        key = tuple(int(w[k]) for k in ("octave", "y", "x", "scale", "off_x", "off_y", "off_s", "contrast", "moves"))
        th, d = got[key][int(w["rank"])]
        assert d == w["desc"].tolist() and (th is None or th == int(w["theta"]))
    eng = rep["descriptor_engine"]
    assert eng["descriptors"] == len(want) == rep["frames"][0]["descriptors"]
    assert eng["status"]["dropped_full"] == eng["status"]["dropped_late"] == 0
    # one frame: no frame rate measured, so no rate claimed; the sensor's rate is reported beside it
    assert rep["fps_measured"] is None and eng["descriptors_per_s"] is None
    assert rep["fps_sensor"] == pytest.approx(30.0)
    assert rep["frames"][0]["intact"] and rep["frames"][0]["features_undescribed"] == 0
    assert rep["losses"]["unaccounted"] == [] and rep["losses"]["frames_damaged"] == []


def test_match_equals_match_rtl(tmp_path):
    """``match`` (golden's integer descriptor, the hardware's) and ``match --rtl`` (the simulated
    hardware's descriptors) on a photograph and its rotation give the same pairs, in the same order:
    both put the records in canonical order and keep one of each set of twins before FLANN."""
    needs_verilator()
    a, b, pa, pb, hp = rotated_pair(tmp_path, 20)
    reps = []
    for extra in ([], ["--rtl"]):
        out = tmp_path / f"m{len(extra)}.json"
        assert main(["match", str(pa), str(pb), "--homography", str(hp), "--json", str(out), *extra]) == 0
        reps.append(json.loads(out.read_text()))
    gold, rtl = reps
    assert {"features_a", "features_b", "matches", "correct", "correct_rate", "pairs"} <= set(gold)
    assert rtl["pairs"] == gold["pairs"] and rtl["correct"] == gold["correct"]
    assert gold["matches"] > 100 and gold["correct_rate"] > 0.9
    assert rtl["descriptors_a"] == gold["descriptors_a"] and rtl["twins_removed"] == gold["twins_removed"]
    assert rtl["source"] == "rtl (verilator)" and gold["descriptor"] == "integer (the hardware's)"
