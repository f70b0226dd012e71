# amaranth: UnusedElaboratable=no
"""VCD output: a window of cycles, a size limit that names --vcd-cycles, an unwritable path refused
before anything runs, the file written under a temporary name."""

import contextlib
import shutil

import pytest
from vcdvcd import VCDVCD

from sim.backends import Build, Monitors, RunSpec, Vcd, simulate
from sim.backends import verilator as vl
from sim.backends.vcd import VcdPath, VcdTooLarge, parse_vcd_cycles
from sim.io import OutputError, UserError

from .test_cli import run_cli
from .test_sim_backends import Reg, assert_same, pixels

PERIOD = 20_000_000                     # fs, 50 MHz
PHASE = PERIOD // 2


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    d = tmp_path_factory.mktemp("cache")
    for rt in vl.cache_root().glob("runtime-*"):
        shutil.copytree(rt, d / "verilator" / rt.name)
    return d


def reg(backend, cache, n=50, vcd=None):
    return simulate(RunSpec(Reg(), {"i": pixels(n)}, {"o": n}, {"sync": 50e6}, backend=backend,
                            monitors=Monitors(["count"]), build=Build(str(cache)), vcd=vcd))


def times_and_clock(path):
    """The VCD's timestamps (fs) and the times at which ``clk`` rises."""
    text = path.read_text()
    scale = 1000 if "1 ps" in text or "1ps" in text else 1
    stamps = [int(ln[1:]) * scale for ln in text.splitlines() if ln.startswith("#")]
    v = VCDVCD(str(path))
    clk = min((s for s in v.signals if s.split(".")[-1] == "clk"), key=lambda s: s.count("."))   # the top's
    rises = [t * scale for t, val in v[clk].tv if val == "1"]
    return stamps, rises


@pytest.mark.parametrize("backend", ["verilator", "pysim"])
def test_window_holds_only_that_window(backend, cache, tmp_path):
    path = tmp_path / "w.vcd"
    r = reg(backend, cache, vcd=Vcd(str(path), cycles="10:20"))
    lo, hi = PHASE + 9 * PERIOD, PHASE + 19 * PERIOD        # rising edges 10 and 20
    stamps, rises = times_and_clock(path)
    assert min(stamps) == lo and max(stamps) < hi, (min(stamps), max(stamps))
    assert rises == [PHASE + k * PERIOD for k in range(9, 19)]          # edges 10..19, nothing else
    assert_same(r, reg(backend, cache))                                  # the same simulation
    assert [p.name for p in tmp_path.iterdir()] == ["w.vcd"]             # no temporary left


@pytest.mark.parametrize("backend", ["verilator", "pysim"])
def test_first_n_cycles(backend, cache, tmp_path):
    path = tmp_path / "first.vcd"
    reg(backend, cache, vcd=Vcd(VcdPath(path, parse_vcd_cycles("5"))))   # the CLI's way: the window rides on the path
    stamps, rises = times_and_clock(path)
    assert min(stamps) == 0 and max(stamps) < PHASE + 4 * PERIOD
    assert rises == [PHASE + k * PERIOD for k in range(4)]


@pytest.mark.parametrize("backend", ["verilator", "pysim"])
def test_over_the_limit_is_refused(backend, cache, tmp_path):
    path = tmp_path / "big.vcd"
    with pytest.raises(VcdTooLarge, match=r"--vcd-cycles") as e:
        reg(backend, cache, n=3000, vcd=Vcd(str(path), limit=20_000))
    assert "over the limit of" in str(e.value) and "\n" not in str(e.value)
    if backend == "verilator":
        assert "would be about" in str(e.value)              # estimated from a short window, before writing
    assert list(tmp_path.iterdir()) == []                                # nothing under the name, no temporary
    # a window is the way out
    reg(backend, cache, n=3000, vcd=Vcd(str(path), cycles=100, limit=20_000))
    assert path.stat().st_size < 20_000


def test_whole_vcd_under_the_limit(cache, tmp_path):
    """A run longer than the probe window, under the limit: written whole (the estimate ran first)."""
    path = tmp_path / "all.vcd"
    r = reg("verilator", cache, n=3000, vcd=Vcd(str(path)))
    stamps, rises = times_and_clock(path)
    assert len(rises) == r.cycles["sync"] == 3001 and max(stamps) == r.time_fs


def test_unwritable_path_is_refused_before_the_build(tmp_path):
    for bad in ("/proc/x.vcd", str(tmp_path / "missing" / "x.vcd"), str(tmp_path)):
        with pytest.raises(OutputError) as e:
            simulate(RunSpec(Reg(), {"i": pixels(3)}, {"o": 3}, {"sync": 1e6}, vcd=Vcd(bad),
                             build=Build(str(tmp_path / "c"))))
        assert bad in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "c").exists()                                 # nothing was built


def test_vcd_cycles_parsing():
    assert parse_vcd_cycles("7") == (0, 7) and parse_vcd_cycles("3:9") == (3, 9) and parse_vcd_cycles(None) is None
    for bad in ("x", "5:5", "9:3", "-1", "1:2:3"):
        with pytest.raises(UserError, match="--vcd-cycles"):
            parse_vcd_cycles(bad)


def test_cli_unwritable_vcd_is_one_line(tmp_path):
    rc, _, err = run_cli("simulate", "--vcd", "/proc/x.vcd", "--json", tmp_path / "o.json")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("siftrtl: error: /proc/x.vcd"), err
    assert not (tmp_path / "o.json").exists()


def test_cli_over_the_limit_names_vcd_cycles(tmp_path, monkeypatch):
    monkeypatch.setenv("SIFTRTL_VCD_LIMIT", "10000")
    vcd = tmp_path / "w.vcd"
    rc, _, err = run_cli("simulate", "--backend", "pysim", "--vcd", vcd, "--set", "width=32", "--set", "height=24",
                         "--set", "octaves=2", "--set", "fifo_depths=127,256", "--set", "kp_border=3")
    msg = err[err.find("siftrtl: error:"):].strip()           # after what the progress bar left
    assert rc == 2 and msg.startswith("siftrtl: error: --vcd") and "--vcd-cycles" in msg, err
    assert len(msg.splitlines()) == 1
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []
    rc, _, err = run_cli("simulate", "--vcd-cycles", "10")
    assert rc == 2 and "--vcd-cycles needs --vcd" in err


def test_harness_that_cannot_open_its_vcd_is_an_output_error(cache, tmp_path, monkeypatch):
    """Were the file to vanish between the check and the run, the model says so instead of exiting 0."""
    @contextlib.contextmanager
    def nowhere(path, mode="w"):
        yield str(tmp_path / "gone" / "x.vcd")

    monkeypatch.setattr(vl, "atomic_output", nowhere)          # the backend's own (module-level) import
    with pytest.raises(OutputError, match="cannot write the VCD file"):
        reg("verilator", cache, vcd=Vcd(str(tmp_path / "x.vcd")))
