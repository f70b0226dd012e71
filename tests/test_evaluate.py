"""golden.match and sim.experiments.evaluate: matching, the evaluation harness (V-A), and the accuracy
acceptance on the held-out test set."""

import cv2
import numpy as np
import pytest

from golden.config import DEFAULT
from golden.match import correct_matches, match, read_homography
from golden.pipeline import run
from sim.experiments.evaluate import RATIOS, bench_golden, evaluate, format_groups, format_table, load_image


def test_correct_matches_known_points():
    H = np.array([[1.0, 0.0, 10.0], [0.0, 1.0, -5.0], [0.0, 0.0, 1.0]])
    a = np.array([[0, 0], [100, 50], [20, 20], [3, 4]], float)
    b = np.array([[10, -5], [114, 45], [30, 15 + 3.0], [13 + 3.1, -1]], float)
    assert correct_matches(a, b, H).tolist() == [True, False, True, False]
    assert correct_matches(a, b, H, tol=3.2).tolist() == [True, False, True, True]
    assert correct_matches(np.zeros((0, 2)), np.zeros((0, 2)), H).shape == (0,)
    with pytest.raises(ValueError, match="one row per match"):
        correct_matches(a, b[:2], H)


def test_read_homography(tmp_path):
    H = np.array([[0.9, -0.1, 3.0], [0.1, 0.9, -2.5], [0.0, 0.0, 1.0]])
    p = tmp_path / "h.txt"
    np.savetxt(p, H)
    assert np.allclose(read_homography(p), H)
    bad = {"shape": "1 2 3\n4 5 6\n", "cols": "1 2\n3 4\n5 6\n", "text": "1 0 0\n0 x 0\n0 0 1\n",
           "nan": "1 0 0\n0 nan 0\n0 0 1\n", "singular": "1 2 3\n2 4 6\n0 0 1\n", "empty": ""}
    for name, text in bad.items():
        f = tmp_path / f"{name}.txt"
        f.write_text(text)
        with pytest.raises(ValueError, match="homography"):
            read_homography(f)
    with pytest.raises(ValueError, match="cannot read"):
        read_homography(tmp_path / "missing.txt")


def test_match_basics():
    rng = np.random.default_rng(1)
    d = rng.integers(0, 100, size=(50, 128)).astype(np.uint8)
    m = match(d, d)
    assert len(m) == 50 and np.array_equal(m[:, 0], m[:, 1])
    assert match(d, d[:1]).shape == (0, 2)      # no second neighbour: the ratio test cannot pass
    assert match(d[:0], d).shape == (0, 2)
    with pytest.raises(ValueError):
        match(d, d[:, :64])


def test_quick_evaluation():
    res = evaluate("dev", images=["coffee"], transforms=["rot30", "scale0.8"], progress=False)
    assert len(res["pairs"]) == 2 and res["set"] == "dev"
    for p in res["pairs"]:
        for meth in ("golden", "opencv"):
            r = p[meth]
            assert r["features_a"] >= 12 and 0 <= r["repeated"] <= r["mapped_inside"] <= r["features_a"]
            assert list(r["by_ratio"]) == ["0.6", "0.7", "0.8"]
            counts = [r["by_ratio"][k]["matches"] for k in ("0.6", "0.7", "0.8")]
            assert 0 < counts[0] <= counts[1] <= counts[2]          # a looser ratio keeps more matches
    for meth, a in res["average"].items():
        for b in a["by_ratio"].values():
            assert 0 <= b["correct"] <= min(b["matches"], a["repeated"]) and 0.0 <= b["rate"] <= 1.0
            assert b["recall"] == b["correct"] / a["repeated"]
    assert res["average"]["opencv"]["by_ratio"]["0.6"]["rate"] > 0.8
    table = format_table(res)
    assert table.count("\n") == 1 + 2 * len(RATIOS) and "| OpenCV | 0.8 |" in table and "recall" in table
    assert format_groups(res).count("\n") == 3 and "rot30" in format_groups(res)


def test_bench_golden():
    """The benchmark times what it says: the golden pipeline's features and OpenCV's on the same frame
    (counted here independently), both timed (the figures themselves are printed, not asserted)."""
    img = load_image("camera")
    b = bench_golden(img, repeats=1)
    assert b["golden_features"] == len(run(img, DEFAULT).features)
    assert b["opencv_features"] == len(cv2.SIFT_create().detect(img, None))
    assert b["golden_s_per_frame"] > 0 and b["opencv_s_per_frame"] > 0 and b["opencv_1thread_s_per_frame"] > 0


@pytest.fixture(scope="module")
def test_set_result():
    return evaluate("test", progress=False)


def test_accuracy_acceptance(test_set_result):
    """The accuracy acceptance, on the held-out TEST set (83 pairs no parameter was chosen on), golden (= the
    RTL) and OpenCV SIFT matched the same way at the same ratio: at 0.8 the rate within 2 points of
    OpenCV's and at least as many correct matches; at 0.6 the rate within 1 point; repeatability at least
    OpenCV's; at least 12 features (keypoints) on every frame. Measured (README "Accuracy"): 0.6 99.0 % vs
    98.5 %, 0.8 95.0 % vs 94.7 % with 43,561 vs 27,795 correct matches, repeatability 75.0 % vs 73.8 %."""
    res = test_set_result
    g, cv = res["average"]["golden"], res["average"]["opencv"]
    assert len(res["pairs"]) == 83
    assert g["min_keypoints"] >= 12, g["min_keypoints"]
    g8, c8 = g["by_ratio"]["0.8"], cv["by_ratio"]["0.8"]
    g6, c6 = g["by_ratio"]["0.6"], cv["by_ratio"]["0.6"]
    assert g8["rate"] >= c8["rate"] - 0.02, (g8["rate"], c8["rate"])
    assert g8["correct"] >= c8["correct"], (g8["correct"], c8["correct"])
    assert g6["rate"] >= c6["rate"] - 0.01, (g6["rate"], c6["rate"])
    assert g["repeatability"] >= cv["repeatability"], (g["repeatability"], cv["repeatability"])
    # README "Accuracy": golden's figures pinned, rates within 1 point, correct matches within 10 %
    assert g6["rate"] == pytest.approx(0.990, abs=0.01) and g8["rate"] == pytest.approx(0.950, abs=0.01)
    assert g6["correct"] == pytest.approx(30544, rel=0.1) and g8["correct"] == pytest.approx(43561, rel=0.1)
    # the real stereo pairs (a true viewpoint change, disparity ground truth) are in it and score
    stereo = [p for p in res["pairs"] if p["kind"] == "stereo"]
    assert len(stereo) == 3 and all(p["golden"]["by_ratio"]["0.8"]["correct"] > 0 for p in stereo)
