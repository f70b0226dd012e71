"""Hostile and out-of-range input refused with one line and exit status 2, before any work: images whose
header claims a huge size, frames too large for the golden model's memory, a damaged explore results
file, numeric options out of range and argparse's usage errors. Fast: nothing is simulated."""

import json
import struct
import zlib

import cv2
import numpy as np
import pytest

import sim.experiments.explore.driver as ex
from golden.config import MAX_FRAME_PIXELS, MAX_FRAME_SIDE, ConfigError, SiftConfig
from sim.cli.main import build_parser, main
from sim.io import MAX_IMAGE_PIXELS, SAMPLE, UserError, image_size, load_frames, load_image


def one_line_error(capsys, argv, *needles):
    """Run ``siftrtl argv``: exit status 2, stderr exactly one ``siftrtl: error:`` line holding every needle."""
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert rc == 2, (rc, cap.err)
    assert len(lines) == 1 and lines[0].startswith("siftrtl: error: "), cap.err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def forged_png(path, width=100000, height=100000):
    """A valid PNG signature and IHDR (correct CRC) claiming ``width`` x ``height``, a tiny IDAT: 1 KB."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)        # 8-bit grey
    idat = zlib.compress(bytes(900), 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b""))
    return path


# ---------------------------------------------------------------- A. bounded input
def test_forged_png_header_refused_before_decoding(tmp_path, capsys, monkeypatch):
    png = forged_png(tmp_path / "bomb.png")
    assert png.stat().st_size < 1100 and image_size(png) == (100000, 100000)
    decoded = []
    real = cv2.imread
    monkeypatch.setattr(cv2, "imread", lambda *a, **k: decoded.append(a) or real(*a, **k))
    one_line_error(capsys, ["golden", png], "bomb.png", "100000x100000", f"{MAX_IMAGE_PIXELS / 1e6:g} megapixels")
    one_line_error(capsys, ["match", SAMPLE, png], "bomb.png", "megapixels")
    with pytest.raises(UserError, match="megapixels"):
        load_frames([png], 320, 240)
    assert [a[0] for a in decoded if "bomb" in str(a[0])] == []       # refused from the header alone
    assert not list(tmp_path.glob("*.json"))


def test_image_size_of_every_header_format(tmp_path):
    """The header reader agrees with OpenCV's encoders, and a size just under the limit passes."""
    img = np.random.default_rng(0).integers(0, 255, (37, 53, 3), dtype=np.uint8)
    for ext in ("png", "jpg", "bmp", "tif", "ppm", "pgm", "pbm", "webp", "pam"):
        p = tmp_path / f"x.{ext}"
        assert cv2.imwrite(str(p), img[..., 0] if ext in ("pgm", "pbm") else img)
        assert image_size(p) == (53, 37), ext
    p = tmp_path / "p.jpg"
    cv2.imwrite(str(p), img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert image_size(p) == (53, 37)
    assert image_size(SAMPLE) == (320, 240)
    ok = tmp_path / "fine.png"
    cv2.imwrite(str(ok), img)
    frame, resized = load_image(ok, 32, 24)
    assert frame.shape == (24, 32) and resized


def test_opencv_error_is_one_line(tmp_path, capsys, monkeypatch):
    def boom(*a, **k):
        raise cv2.error("OpenCV(5) loadsave.cpp:80: error: (-215:Assertion failed) pixels <= LIMIT\nmore")

    monkeypatch.setattr(cv2, "imread", boom)
    one_line_error(capsys, ["golden", SAMPLE], "OpenCV cannot decode it")


@pytest.mark.parametrize("sets, needle", [
    (["width=100000"], "MAX_FRAME_SIDE"),
    (["height=9000"], "MAX_FRAME_SIDE"),
    (["width=4096", "height=4096"], "MAX_FRAME_PIXELS"),
])
def test_frame_too_large_for_memory(capsys, sets, needle):
    # the configuration first: without the bound, the command would go on to allocate tens of GB
    with pytest.raises(ConfigError, match=needle):
        SiftConfig(**{k: int(v) for k, v in (s.split("=") for s in sets)})
    one_line_error(capsys, ["golden"] + [a for s in sets for a in ("--set", s)], "bad configuration", needle)


def test_frame_bound_admits_the_presets():
    assert SiftConfig(width=1280, height=720).width == 1280
    assert SiftConfig(width=3840, height=2160).height == 2160 and 3840 * 2160 <= MAX_FRAME_PIXELS
    assert SiftConfig(width=MAX_FRAME_SIDE, height=1024).width == MAX_FRAME_SIDE


ACC_ONLY = """
name = "acc"
measure = ["accuracy"]
references = false
[base]
width = 64
height = 48
[grid]
contrast_threshold = [2.0, 3.0]
[accuracy]
quick = true
"""

GOOD_KEY = "ab" * 32


@pytest.mark.parametrize("lines, bad_line, needle", [
    (['{"key": 5}'], 1, "'key' must be a sha256"),
    ([json.dumps({"key": GOOD_KEY}), "[1, 2]"], 2, "not a JSON object"),
    (["{not json", json.dumps({"key": GOOD_KEY})], 1, "not a JSON object"),
    ([json.dumps({"key": GOOD_KEY, "area": 3})], 1, "'area' must be an object"),
    ([json.dumps({"key": GOOD_KEY, "area": {"aluts": "many", "ram_bits": 0}})], 1, "'area.aluts'"),
    ([json.dumps({"key": GOOD_KEY, "accuracy": {"0.6": 1}})], 1, "'accuracy'"),
])
def test_bad_results_line_refused_before_measuring(tmp_path, capsys, monkeypatch, lines, bad_line, needle):
    started = []
    monkeypatch.setattr(ex, "_client", lambda *a, **k: started.append(a) or (_ for _ in ()).throw(
        RuntimeError("a cluster was started")))
    space = tmp_path / "space.toml"
    space.write_text(ACC_ONLY)
    out = tmp_path / "out"
    out.mkdir()
    res = out / "results.jsonl"
    text = "".join(ln + "\n" for ln in lines)
    res.write_text(text)
    one_line_error(capsys, ["explore", space, "--out", out, "--no-progress"], str(res), f"line {bad_line} ", needle)
    assert started == []                                    # nothing measured, no cluster
    assert res.read_text() == text and sorted(p.name for p in out.iterdir()) == ["results.jsonl"]


def test_space_ratio_uses_the_same_check(tmp_path, capsys):
    space = tmp_path / "space.toml"
    space.write_text(ACC_ONLY + "ratios = [0.6, 1.0]\n")
    one_line_error(capsys, ["explore", space, "--out", tmp_path / "out"], "ratios", "in (0, 1)")
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- B. numeric options, usage errors
BAD_NUMBERS = [
    (["match", SAMPLE, SAMPLE, "--ratio", "0"], "--ratio"),
    (["match", SAMPLE, SAMPLE, "--ratio", "-0.1"], "--ratio"),
    (["match", SAMPLE, SAMPLE, "--ratio", "nan"], "--ratio"),
    (["match", SAMPLE, SAMPLE, "--ratio", "1.5"], "--ratio"),
    (["match", SAMPLE, SAMPLE, "--ratio", "1"], "--ratio"),
    (["match", SAMPLE, SAMPLE, "--ratio", "inf"], "--ratio"),
    (["evaluate", "--ratio", "1.5"], "--ratio"),
    (["evaluate", "--ratio", "0.6", "--ratio", "nan"], "--ratio"),
    (["sweep", "dog-bits", "--ratio", "0"], "--ratio"),
    (["match", SAMPLE, SAMPLE, "--tol", "-1"], "--tol"),
    (["match", SAMPLE, SAMPLE, "--tol", "0"], "--tol"),
    (["match", SAMPLE, SAMPLE, "--tol", "nan"], "--tol"),
    (["bench", "golden", "--repeats", "0"], "--repeats"),
    (["bench", "sim", "--pysim-cycles", "-5"], "--pysim-cycles"),
    (["simulate", "--frames", "0"], "--frames"),
    (["fifo", "--frames", "-1"], "--frames"),
    (["reproduce", "--workers", "0"], "--workers"),
    (["sweep", "fifo-depth", "--workers", "0"], "--workers"),
    (["sweep", "fifo-depth", "--frames", "0"], "--frames"),
    (["sweep", "fifo-depth", "--pixel-hz", "-1"], "--pixel-hz"),
    (["sweep", "fifo-depth", "--size", "0x48"], "--size"),
    (["sweep", "fifo-depth", "--size", "big"], "--size"),
    (["explore", "example", "--frames", "0"], "--frames"),
    (["explore", "example", "--batch", "-1"], "--batch"),
    (["synth", "--estimate", "--fmax-timeout", "0"], "--fmax-timeout"),
    (["synth", "--estimate", "--fmax-timeout", "inf"], "--fmax-timeout"),
]


@pytest.mark.parametrize("argv, option", BAD_NUMBERS,
                         ids=[" ".join(map(str, a[0][:1] + a[0][-2:])) for a in BAD_NUMBERS])
def test_numeric_option_out_of_range(tmp_path, capsys, monkeypatch, argv, option):
    monkeypatch.chdir(tmp_path)                              # explore/sweep/synth default outputs land here
    one_line_error(capsys, argv, option, f"see siftrtl {argv[0]} --help")
    assert list(tmp_path.iterdir()) == []


def test_numeric_options_in_range_parse():
    a = build_parser().parse_args(["match", "a", "b", "--ratio", "0.99", "--tol", "0.5"])
    assert (a.ratio, a.tol) == (0.99, 0.5)
    assert build_parser().parse_args(["explore", "x", "--batch", "0"]).batch == 0
    assert build_parser().parse_args(["sweep", "fifo-depth"]).size == (320, 240)


@pytest.mark.parametrize("argv, needle", [
    (["match", SAMPLE, SAMPLE, "--ratio", "abc"], "--ratio"),
    (["bench", "nope"], "invalid choice"),
    (["evaluate", "--set-name", "train"], "invalid choice"),
    (["match", SAMPLE], "required: image_b"),
    ([], "required: SUBCOMMAND"),
    (["frobnicate"], "invalid choice"),
    (["golden", "--bogus"], "unrecognized arguments: --bogus"),
    (["evaluate", "--ratio"], "expected one argument"),
])
def test_usage_error_is_one_line(capsys, argv, needle):
    one_line_error(capsys, argv, needle)


def test_help_still_works(capsys):
    assert main(["--help"]) == 0
    assert "usage: siftrtl" in capsys.readouterr().out
    assert main(["match", "--help"]) == 0
    assert "--ratio" in capsys.readouterr().out
