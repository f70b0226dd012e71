"""``siftrtl explore``: the same results.jsonl whatever the number of Dask workers, resume, one-line errors
for bad SPACE files, the sweep shortcuts, retried tasks (Verilator builds: 64x48 with default and 4-word
FIFOs, the ones tests/test_reproduce.py uses)."""

import json
import os
import subprocess
import sys

import pytest

from sim.backends.verilator import cache_root
from sim.cli import main
from sim.experiments.explore import load_space, plan, space_names

from .conftest import needs_verilator

TINY = """
name = "tiny"
references = false
[base]
width = 64
height = 48
pixel_hz = 2304000.0      # the 320x240 pixel clock: short frames, as reproduce --quick
kp_hz = 50000000.0        # the paper's Kp clock: 4-word FIFOs overflow (the photographs need up to 7 at 64x48)
[grid]
fifo_depths = [4, [127, 256, 512]]
param.root = [true, false]
[accuracy]
quick = true
[cycles]
images = ["coffee", "camera"]
[area]
block = "kpfifo"          # octave 0's FIFO: two clock domains, and it sees the FIFO depth
"""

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


def _space(tmp_path, text, name="space.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _explore(space, out, *extra):
    return main(["explore", space, "--out", str(out), "--no-progress", *extra])


def _area_cache(tmp_path, monkeypatch, name):
    """A fresh area cache (so that each run really estimates) sharing the real Verilator builds."""
    real = cache_root()
    real.mkdir(parents=True, exist_ok=True)
    c = tmp_path / name
    c.mkdir()
    (c / "verilator").symlink_to(real, target_is_directory=True)
    monkeypatch.setenv("SIFTRTL_CACHE", str(c))


def _tasks(out):
    return [json.loads(ln)["task"] for ln in (out / "timings.jsonl").read_text().splitlines()]


def test_same_results_on_two_workers_and_one(tmp_path, monkeypatch):
    needs_verilator()
    space = _space(tmp_path, TINY)
    _area_cache(tmp_path, monkeypatch, "cache2")
    assert _explore(space, tmp_path / "w2", "--cluster", "local:2") == 0
    _area_cache(tmp_path, monkeypatch, "cache1")
    assert _explore(space, tmp_path / "w1", "--cluster", "local:1") == 0
    two = (tmp_path / "w2" / "results.jsonl").read_text().splitlines()
    one = (tmp_path / "w1" / "results.jsonl").read_text().splitlines()
    assert len(two) == 4 and set(two) == set(one)
    assert two == one                                # the final file is sorted by key: byte for byte
    rows = [json.loads(ln) for ln in two]
    assert len({r["key"] for r in rows}) == 4
    for r in rows:
        assert set(r) >= {"config", "descriptor", "accuracy", "area", "cycles", "throughput", "inputs", "versions"}
        assert r["config"]["width"] == 64 and r["inputs"]["area"] == {"block": "kpfifo"}
        assert r["area"]["aluts"] > 0 and r["cycles"]["frames"] == 2
        assert r["cycles"]["camera_overruns"] == 0             # the camera's pixels, all taken
        assert r["accuracy"]["0.6"]["pairs"] == 4 and "0.8" in r["accuracy"]
        assert r["throughput"]["clocks_needed_hz"]["pixel_hz"] > 0
    small = [r for r in rows if r["config"]["fifo_depths"] == [4, 4, 4]]
    assert len(small) == 2 and all(any(r["cycles"]["fifo_overflow"]) for r in small)
    # points the hardware cannot tell apart share tasks: 2 FIFO designs x 1 batch, 2 descriptor settings
    # x 2 images (golden does not see the FIFOs), 2 design hashes and 2 area estimates (not 4)
    tasks = _tasks(tmp_path / "w2")
    assert sum(t.startswith("cyc-") for t in tasks) == 2 and sum(t.startswith("acc-") for t in tasks) == 4
    assert sum(t.startswith("design-") for t in tasks) == 2 and sum(t.startswith("area-") for t in tasks) == 2
    assert len({r["area"]["design"] for r in rows}) == 2
    assert (tmp_path / "w1" / "pareto.png").stat().st_size > 1000
    assert "Pareto front" in (tmp_path / "w1" / "pareto.md").read_text()


def test_design_hash_ignores_python_hash_seed():
    """Amaranth orders a two-domain block's ports by Python's string hashing; the design hash must not."""
    prog = ("from amaranth.back import rtlil; import hashlib; from golden.config import SiftConfig; "
            "from synth.verilog import build_block; from sim.experiments.explore import design_task, code_hash; "
            "cfg = SiftConfig(width=64, height=48); "
            "t = rtlil.convert(build_block('kpfifo', cfg), name='kpfifo', emit_src=False); "
            "print(hashlib.sha256(t.encode()).hexdigest(), design_task(cfg, 'kpfifo', code_hash(('area',)))[0])")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    got = [subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, check=True,
                          env=dict(env, PYTHONHASHSEED=seed)).stdout.split() for seed in ("1", "2")]
    assert got[0][0] != got[1][0]            # the raw text differs between the two seeds...
    assert got[0][1] == got[1][1]            # ...the canonical one does not


def test_rerun_measures_nothing_and_resumes_a_cut_file(tmp_path):
    space = _space(tmp_path, ACC_ONLY)
    out = tmp_path / "o"
    assert _explore(space, out, "--cluster", "local:1") == 0
    res = out / "results.jsonl"
    first = res.read_bytes()
    assert len(first.splitlines()) == 2
    # a rerun starts no cluster, runs no task and leaves the file as it was
    assert _explore(space, out, "--cluster", "local:1") == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["measured"], run["skipped"], run["tasks"]) == (0, 2, 0)
    assert res.read_bytes() == first
    # an interrupted run: one whole line and half of the next
    lines = first.splitlines(keepends=True)
    res.write_bytes(lines[0] + lines[1][:40])
    assert _explore(space, out, "--cluster", "local:1") == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["measured"], run["skipped"], run["tasks"]) == (1, 1, 2)
    assert res.read_bytes() == first


BAD = [
    ("missing", None, "no such file"),
    ("toml", "grid = [1,\n", "not valid TOML"),
    ("topkey", "[grdi]\ndog_bits = [4]\n", "unknown key 'grdi'"),
    ("field", "[grid]\ndog_bit = [4, 5]\n", "unknown field 'dog_bit' (did you mean dog_bits?)"),
    ("type", "[grid]\ndog_bits = [4, \"five\"]\n", "dog_bits: an integer"),
    ("notlist", "[grid]\ndog_bits = 5\n", "a grid value is a list"),
    ("value", "[grid]\ndog_bits = [5, 13]\n", "signed dog_bits must be 2..12"),
    ("empty", "[grid]\n", "[grid] is empty"),
    ("emptylist", "[grid]\ndog_bits = []\n", "empty list"),
    ("nopoint", "measure = [\"accuracy\"]\n", "no point"),
    ("preset", "[grid]\npreset = [\"default\", \"papper\"]\n", "unknown preset 'papper'"),
    ("measure", "measure = [\"speed\"]\n[grid]\ndog_bits = [5]\n", "unknown 'speed'"),
    ("param", "[[point]]\nparam.clampp = 0.1\n", "unknown descriptor parameter"),
    ("image", "[grid]\ndog_bits = [5]\n[cycles]\nimages = [\"nonexistent.png\"]\n",
     "[cycles] images: nonexistent.png: no such file"),
]


@pytest.mark.parametrize("case, text, needle", BAD, ids=[b[0] for b in BAD])
def test_bad_space_one_line_error_nothing_written(tmp_path, capsys, case, text, needle):
    space = str(tmp_path / "none.toml") if text is None else _space(tmp_path, text)
    out = tmp_path / "out"
    assert _explore(space, out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("siftrtl: error:") and needle in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("argv, needle", [
    (["--cluster", "somewhere"], "--cluster"),
    (["--cluster", "local:0"], "local:N"),
    (["--measure", "accuracy,speed"], "--measure"),
    (["--set", "dog_bits=x"], "--set dog_bits"),
    (["--frames", "0"], "--frames"),
])
def test_bad_options(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    assert _explore(_space(tmp_path, ACC_ONLY), out, *argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("siftrtl: error:") and needle in err[0], err
    assert not out.exists()


def test_sweep_shortcuts_run_through_explore(tmp_path):
    needs_verilator()
    out = tmp_path / "bits"
    assert main(["sweep", "dog-bits", "--bits", "4,5", "--quick", "--size", "64x48", "--out", str(out)]) == 0
    r = json.loads((out / "sweep_dog_bits.json").read_text())
    assert [p["bits"] for p in r["points"]] == [4, 5]
    assert len((out / "results.jsonl").read_text().splitlines()) == 2
    out = tmp_path / "fifo"
    assert main(["sweep", "fifo-depth", "--depths", "4", "--size", "64x48", "--pixel-hz", "2304000",
                 "--frames", "2", "--set", "kp_hz=50e6", "--out", str(out)]) == 0
    r = json.loads((out / "sweep_fifo_depth.json").read_text())
    assert r["frames"] == ["coffee", "camera"] and r["points"][0]["depths"] == [4, 4, 4]
    assert any(r["points"][0]["overflow"])
    line = json.loads((out / "results.jsonl").read_text())
    assert line["inputs"]["cycles"]["batch"] == 2            # fifo-depth.toml: all frames in one run


@pytest.mark.parametrize("mode", ["raise", "exit"])
def test_a_failed_task_is_retried(tmp_path, monkeypatch, mode):
    space = _space(tmp_path, ACC_ONLY)
    assert _explore(space, tmp_path / "clean", "--cluster", "local:1") == 0
    marker = tmp_path / "fault"
    monkeypatch.setenv("SIFTRTL_EXPLORE_FAULT", f"{mode}:{marker}")
    assert _explore(space, tmp_path / "faulty", "--cluster", "local:1") == 0
    assert marker.exists()                        # the fault did fire: one task raised or killed its worker
    assert (tmp_path / "faulty" / "results.jsonl").read_bytes() == (tmp_path / "clean" / "results.jsonl").read_bytes()


def test_space_files_bundled_and_valid():
    assert set(space_names()) >= {"fifo-depth", "dog-bits", "fig2", "fig5", "example"}
    for n in space_names():
        s = load_space(n)
        assert plan(s)
    ex = load_space("example")
    fields = set().union(*(p.fields for p in ex.points))
    assert {"dog_bits", "dog_frac_bits", "cordic_iterations", "contrast_threshold"} <= fields
    assert len(ex.points) >= 24 and {p.mark for p in ex.points} >= {"default", "paper"}
