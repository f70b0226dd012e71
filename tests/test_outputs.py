"""Outputs are what they say: every file and directory a command writes goes through one atomic helper
(:mod:`synth.files`), an output that cannot be written is one line and exit 2 *before* the work, a
failure while writing is the same line, and a failed run leaves nothing behind. Also the outputs'
contents that users read: rate plots with a fitted axis, ``bench golden``'s table, synth's progress.

All in-process and fast: the work itself (golden model, simulation, Yosys) is monkeypatched away
wherever the test is about what happens before or after it.
"""

import errno
import io
import json
import os
import pathlib
import time

import numpy as np
import pytest
from matplotlib.figure import Figure

import golden.pipeline
import sim.cli.commands as commands
import sim.cli.synth as synth_cli
import sim.experiments.evaluate as ev
import sim.plots
from golden.pipeline import run
from sim.cli import main
from sim.io import SAMPLE, write_json
from sim.plots import plot_bars, plot_sweep_bits, rate_limits
from synth.files import OutputError, atomic_dir, atomic_output, check_dir, check_writable
from synth.progress import BlockProgress

PROC = pathlib.Path("/proc")
needs_proc = pytest.mark.skipif(not PROC.is_dir(), reason="needs /proc (Linux)")


def _no_work(*a, **k):
    raise AssertionError("the work started before the outputs were checked")


def _run(capsys, argv):
    """``siftrtl argv`` in-process: ``(rc, stdout, stderr lines)``; argparse's exit counts as rc."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, [ln for ln in err.splitlines() if ln.strip()]


def _one_line_error(rc, err, needle):
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("siftrtl: error:") and needle in err[0], err


# ------------------------------------------------------------------------------- checked before the work
@pytest.fixture
def no_work(monkeypatch):
    """Every command's work replaced by a failure: a test passes only if the output check comes first."""
    for mod, name in ((golden.pipeline, "run"), (commands, "_golden_frame"), (commands, "load_image"),
                      (commands, "load_frames"), (commands, "_run_system"), (ev, "evaluate"),
                      (ev, "bench_golden"), (synth_cli, "emit"), (synth_cli, "plan"), (synth_cli, "estimate")):
        monkeypatch.setattr(mod, name, _no_work)


@needs_proc
@pytest.mark.parametrize("argv", [
    ["golden", "--json", "/proc/x.json"],
    ["golden", "--plot", "/proc/x.png"],
    ["match", SAMPLE, SAMPLE, "--json", "/proc/x.json"],
    ["match", SAMPLE, SAMPLE, "--plot", "/proc/x.png"],
    ["evaluate", "--json", "/proc/x.json"],
    ["evaluate", "--plot", "/proc/x.png"],
    ["bench", "golden", "--json", "/proc/x.json"],
    ["bench", "sim", "--json", "/proc/x.json"],
    ["simulate", "--json", "/proc/x.json"],
    ["simulate", "--plot", "/proc/x.png"],
    ["fifo", "--json", "/proc/x.json"],
    ["fifo", "--plot", "/proc/x.png"],
    ["verilog", "--block", "arbiter", "-o", "/proc/x.v"],
    ["synth", "--block", "arbiter", "--out", "/proc/siftrtl-x"],
], ids=lambda a: " ".join(map(str, a)))
def test_unwritable_output_is_one_line_before_the_work(capsys, no_work, argv):
    # /proc: os.access says "writable" to root, and every file creation there fails
    rc, out, err = _run(capsys, argv)
    _one_line_error(rc, err, "/proc")
    assert not out


@needs_proc
def test_golden_json_in_proc_does_not_run_the_model(capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(golden.pipeline, "run", lambda *a, **k: calls.append(a))
    rc, _, err = _run(capsys, ["golden", "--json", "/proc/x.json"])
    _one_line_error(rc, err, "/proc/x.json: cannot write in directory /proc")
    assert calls == []


def test_plot_format_checked_before_the_work(capsys, no_work, tmp_path):
    rc, _, err = _run(capsys, ["golden", "--plot", tmp_path / "f.xyz"])
    _one_line_error(rc, err, "cannot write .xyz images")
    assert list(tmp_path.iterdir()) == []


def test_check_writable_refuses_devices_and_leaves_nothing(tmp_path):
    with pytest.raises(OutputError, match="not a regular file"):
        check_writable("/dev/null")       # the rename into place would replace the device
    check_writable(tmp_path / "x.json")
    check_dir(tmp_path / "new" / "dir")
    assert list(tmp_path.iterdir()) == []      # the probes are gone and no directory was made


# ------------------------------------------------------------------------------- failures at write time
def test_write_error_becomes_output_error(tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(json, "dump", full)
    with pytest.raises(OutputError, match=r"x.json: cannot write \(No space left on device\)"):
        write_json(tmp_path / "x.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_write_error_on_golden_is_one_line(capsys, tmp_path, monkeypatch):
    def full(path, obj):
        with atomic_output(path):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(commands, "write_json", full)
    monkeypatch.setattr(commands, "_golden_frame", _fake_golden_frame)
    rc, _, err = _run(capsys, ["golden", "--json", tmp_path / "g.json"])
    _one_line_error(rc, err, "No space left on device")
    assert list(tmp_path.iterdir()) == []


def _fake_golden_frame(frame, cfg, params):
    fr = run(np.zeros((cfg.height, cfg.width), np.uint8), cfg)       # a flat frame: no feature, fast
    return fr, np.zeros(0, int), np.zeros(0), np.zeros((0, 128), np.uint8)


def test_plot_goes_through_the_atomic_helper(tmp_path, monkeypatch):
    final = tmp_path / "bars.png"
    seen = []
    real = Figure.savefig

    def half_then_fail(self, fname, **kw):
        seen.append((fname, kw.get("format")))
        pathlib.Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(Figure, "savefig", half_then_fail)
    with pytest.raises(OutputError, match="bars.png: cannot write"):
        plot_bars(final, ["a", "b"], {"s": [1, 2]}, "t")
    assert not final.exists() and list(tmp_path.iterdir()) == []       # no half plot, no temporary
    (fname, fmt), = seen
    assert pathlib.Path(fname) != final and fname.endswith(".png") and fmt == "png"

    monkeypatch.setattr(Figure, "savefig", real)
    plot_bars(final, ["a", "b"], {"s": [1, 2]}, "t")
    plot_bars(tmp_path / "noext", ["a"], {"s": [1]}, "t")         # no extension: a PNG, as savefig makes
    assert final.read_bytes()[:4] == b"\x89PNG" and (tmp_path / "noext").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bars.png", "noext"]


# ------------------------------------------------------------------------------- synth output directories
def _synth(capsys, out, *extra):
    return _run(capsys, ["synth", "--block", "arbiter", "--out", out, *extra])


@pytest.mark.parametrize("extra,needle", [
    (["--no-plan"], "leaves nothing to do"),
    (["--no-plan", "--estimate", "--fmax-timeout", "0"], "--fmax-timeout"),
])
def test_synth_option_errors_make_no_directory(capsys, tmp_path, extra, needle):
    out = tmp_path / "build" / "sub"
    rc, _, err = _synth(capsys, out, *extra)
    assert rc == 2 and needle in err[-1]
    assert list(tmp_path.iterdir()) == []


def test_synth_failure_after_the_plan_leaves_no_directory(capsys, tmp_path, monkeypatch):
    def nothing(cfg, blocks, **kw):
        for b in blocks:
            kw["progress"](b)
        return {"blocks": [], "skipped": {b: "synthesis failed: boom" for b in blocks}, "total": None,
                "device": "EP2S60F672C3", "family": "Stratix II",
                "capacity": {"aluts": 1, "ram_bits": 1, "mult18": 1}}

    monkeypatch.setattr(synth_cli, "estimate", nothing)
    monkeypatch.setattr(synth_cli, "format_table", lambda est: "table")
    out = tmp_path / "new"
    rc, _, err = _synth(capsys, out, "--estimate")
    _one_line_error(rc, err[-1:], "no block could be estimated")     # after the progress lines
    assert list(tmp_path.iterdir()) == []          # the plan was written, in a temporary directory, gone

    old = tmp_path / "old"
    old.mkdir()
    (old / "keep.txt").write_text("mine")
    rc, _, err = _synth(capsys, old, "--estimate")
    assert rc == 2
    assert [p.name for p in old.iterdir()] == ["keep.txt"]      # the existing directory is as it was


def test_synth_plan_appears_complete(capsys, tmp_path):
    out = tmp_path / "a" / "b"
    rc, stdout, _ = _synth(capsys, out)
    assert rc == 0 and "plan of arbiter" in stdout
    names = sorted(p.name for p in out.iterdir())
    assert "sift_arbiter.v" in names and "build_sift_arbiter.sh" in names
    assert os.access(out / "build_sift_arbiter.sh", os.X_OK)
    assert [p.name for p in tmp_path.rglob("*") if p.name.startswith(".")] == []    # no temporary left
    (out / "keep.txt").write_text("mine")
    assert _synth(capsys, out)[0] == 0                             # into an existing directory: merged
    assert sorted(p.name for p in out.iterdir()) == sorted(names + ["keep.txt"])


def test_atomic_dir_removes_everything_on_failure(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_dir(tmp_path / "x" / "y") as d:
            (d / "f.txt").write_text("half")
            raise RuntimeError("failed mid-way")
    assert list(tmp_path.iterdir()) == []
    with atomic_dir(tmp_path / "x" / "y") as d:
        (d / "sub").mkdir()
        (d / "sub" / "f.txt").write_text("done")
    assert (tmp_path / "x" / "y" / "sub" / "f.txt").read_text() == "done"
    assert [p.name for p in tmp_path.rglob(".*")] == []


# ------------------------------------------------------------------------------- rate plots
def _captured_fig(monkeypatch):
    figs = []
    monkeypatch.setattr(sim.plots, "_save", lambda fig, path, **kw: figs.append(fig))
    return figs


def test_rate_plots_fit_their_axis(tmp_path, monkeypatch):
    figs = _captured_fig(monkeypatch)
    rates = [0.9, 0.93, 0.95]
    pts = [{"features_per_frame": 400 + k, "correct_rate": r, "signed": False, "bits": 4 + k}
           for k, r in enumerate(rates)]
    plot_sweep_bits(tmp_path / "bits.png", pts, 2, 2)
    plot_bars(tmp_path / "abl.png", ["a", "b", "c"], {"rate": rates}, "t", "rate", rate=True)
    ax_bits, ax_abl = figs[0].axes[1], figs[1].axes[0]       # the dog-bits rate axis is the twin (right)
    for ax in (ax_bits, ax_abl):
        lo, hi = ax.get_ylim()
        assert (lo, hi) != (0.0, 1.0)
        assert 0.8 < lo < 0.9 and 0.95 < hi <= 1.0, (lo, hi)          # the data with a margin
        assert "not 0" in ax.get_ylabel()
    assert rate_limits([0.5, 0.5]) == pytest.approx((0.49, 0.51))
    assert rate_limits([0.0, 0.2])[0] == 0.0 and rate_limits([0.99, 1.0])[1] == 1.0
    assert rate_limits([None]) == (0.0, 1.0)


# ------------------------------------------------------------------------------- bench golden
FAKE_BENCH = {
    "golden_s_per_frame": 0.094, "golden_detect_s": 0.038, "golden_describe_s": 0.056,
    "opencv_s_per_frame": 0.0147, "ratio": 6.39, "opencv_threads": 2, "opencv_1thread_s_per_frame": 0.0157,
    "ratio_1thread": 5.99, "descriptor_s_per_feature": 47e-6, "golden_describe_float_s": 0.057,
    "descriptor_int_s_per_feature": 9.1e-6, "golden_describe_int_s": 0.011, "descriptor_int_ratio": 0.194,
    "golden_descriptors_int": 1219, "golden_features": 1000, "golden_descriptors": 1219, "opencv_features": 1100,
    "repeats": 5, "size": [320, 240],
}


def test_bench_golden_prints_a_table_with_units(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(ev, "bench_golden", lambda frame, cfg, repeats=5: dict(FAKE_BENCH))
    out = tmp_path / "b.json"
    rc, stdout, _ = _run(capsys, ["bench", "golden", "--json", out])
    assert rc == 0
    lines = {ln.split("  ")[0].strip(): ln for ln in stdout.splitlines()}
    assert "94.00 ms" in lines["golden model, per frame"]
    assert "14.70 ms" in lines["OpenCV SIFT, per frame"]
    assert "47.00 µs" in lines["float descriptor"] and "per descriptor" in lines["float descriptor"]
    assert "9.10 µs" in lines["integer descriptor"]
    assert "6.39 x" in lines["golden / OpenCV"] and "0.19 x" in lines["integer / float"]
    assert "golden_s_per_frame" not in stdout                       # not the raw dump
    assert json.loads(out.read_text()) == FAKE_BENCH                # the JSON is as it was


# ------------------------------------------------------------------------------- synth progress
class _Log(io.StringIO):
    def isatty(self):
        return False


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_block_progress_names_the_block_and_its_time():
    log = _Log()
    with BlockProgress(["dog", "top"], desc="estimate", file=log, tick=0.05) as p:
        p("dog")
        time.sleep(0.2)                 # a long Yosys run: periodic lines while it runs
        p.stage("nextpnr")
        p("top")
    text = log.getvalue()
    assert "estimate 1/2: dog ..." in text and "estimate 2/2: top ..." in text
    assert "dog: yosys 0 s, still running" in text and "dog: nextpnr ..." in text
    assert "dog: done in" in text and "top: done in" in text

    tty = _Tty()
    with BlockProgress(["dog"], desc="estimate", file=tty, tick=0.05) as p:
        p("dog")
        time.sleep(0.12)
    bar = tty.getvalue()
    assert "estimate: 1/1 blocks" in bar and "elapsed" in bar and "dog: yosys" in bar
