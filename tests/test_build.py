# amaranth: UnusedElaboratable=no
"""``siftrtl build``: the ECP5 flow end to end on small designs (seconds each), its report and its verdict.

Whole-design builds take about 10 minutes a core: they are benchmarks (README "FPGA build"), not tests.
"""

import json

import pytest
from amaranth.hdl import Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.fifo import AsyncFIFO
from amaranth.lib.wiring import In, Out

from synth.build import (
    build,
    cache_key,
    clock_domain_of,
    fit_refusal,
    parse_nextpnr_report,
    timing_verdict,
    yosys_cells,
)
from synth.errors import SynthError
from synth.harness import split_ports

from .test_cli import run_cli


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SIFTRTL_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


class TwoDomains(wiring.Component):
    """A stream from ``a`` to ``b`` through a dual-clock FIFO, a register on each side."""

    i: In(stream.Signature(8))
    o: Out(stream.Signature(8))

    def elaborate(self, platform):
        m = Module()
        m.submodules.f = f = AsyncFIFO(width=8, depth=16, w_domain="a", r_domain="b")
        r = Signal(8)
        m.d.a += r.eq(self.i.payload + 1)
        m.d.comb += [f.w_data.eq(r), f.w_en.eq(self.i.valid), self.i.ready.eq(f.w_rdy),
                     self.o.payload.eq(f.r_data), self.o.valid.eq(f.r_rdy), f.r_en.eq(self.o.ready)]
        return m


def test_arbiter_builds_with_a_bitstream_and_a_report(tmp_path, cache):
    out = tmp_path / "b"
    rc, so, se = run_cli("build", "--block", "arbiter", "--out", out)
    assert rc == 0, se
    rep = json.loads((out / "report.json").read_text())
    assert rep["device"] == "LFE5UM5G-85F-8BG554"
    sync = rep["clocks"]["sync"]
    assert sync["target_mhz"] == 75.0 and sync["fmax_mhz"] >= 75.0
    assert sync["slack_ns"] == pytest.approx(1e3 / 75 - 1e3 / sync["fmax_mhz"], abs=2e-3)
    assert sync["critical_path"]["from"] and sync["critical_path"]["to"]
    used, total = rep["utilisation"]["LUT4"]
    assert 0 < used < total == 83640
    assert set(rep["utilisation"]) >= {"LUT4", "FF", "EBR", "DSP", "LUT RAM"}
    assert set(rep["tools"]) == {"yosys", "nextpnr-ecp5", "ecppack"} and rep["seed"] == 1
    assert (out / "top.bit").stat().st_size > 100_000
    assert "| sync | 75.00 |" in (out / "report.md").read_text()
    # The second run is the cache's, with the same figures.
    rc2, so2, _ = run_cli("build", "--block", "arbiter", "--out", out)
    assert rc2 == 0 and "(cached)" in so2
    assert json.loads((out / "report.json").read_text())["clocks"] == rep["clocks"]


def test_an_impossible_clock_exits_1_naming_the_path_and_keeps_no_bitstream(tmp_path, cache):
    out = tmp_path / "b"
    rc, so, se = run_cli("build", "--block", "arbiter", "--clock", "sync=1000", "--out", out)
    assert rc == 1
    assert "timing missed: sync:" in se and " -> " in se
    assert not (out / "top.bit").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["timing_met"] is False and rep["clocks"]["sync"]["slack_ns"] < 0
    rc, so, se = run_cli("build", "--block", "arbiter", "--clock", "sync=1000", "--out", out,
                         "--allow-timing-fail")
    assert rc == 0 and (out / "top.bit").exists()


def test_each_domain_is_timed_at_its_own_clock(tmp_path, cache):
    res = build(TwoDomains(), {"a": 90e6, "b": 130e6}, out=tmp_path / "b", port_domains={"i": "a", "o": "b"})
    clocks = res.report["clocks"]
    assert set(clocks) == {"a", "b"}
    assert clocks["a"]["target_mhz"] == 90.0 and clocks["b"]["target_mhz"] == 130.0
    assert res.report["timing_met"]
    lpf = (tmp_path / "b" / "top.lpf").read_text()
    assert 'FREQUENCY PORT "core_clk_a_0__io" 90000000.0 HZ' in lpf
    assert 'FREQUENCY PORT "core_clk_b_0__io" 130000000.0 HZ' in lpf


def test_ports_split_by_domain():
    groups = split_ports(TwoDomains(), {"i": "a", "o": "b"})
    assert [len(v) for v in groups["a"][0]] == [8, 1] and [len(v) for v in groups["a"][1]] == [1]
    assert [len(v) for v in groups["b"][0]] == [1] and [len(v) for v in groups["b"][1]] == [8, 1]


def test_report_parser_and_verdict():
    rep = {"fmax": {"$glbnet$domain_clock_kp": {"achieved": 70.0, "constraint": 75.0},
                    "$glbnet$domain_clock_pixel": {"achieved": 60.0, "constraint": 4.8}},
           "critical_paths": [
               {"from": "posedge $glbnet$domain_clock_kp", "to": "posedge $glbnet$domain_clock_kp",
                "path": [{"type": "clk-to-q", "delay": 0.5, "from": {"cell": "a", "port": "Q"},
                          "to": {"cell": "a", "port": "Q"}},
                         {"type": "routing", "delay": 13.78, "from": {"cell": "a", "port": "Q"},
                          "to": {"cell": "z", "port": "D"}}]},
               {"from": "posedge $glbnet$domain_clock_kp", "to": "posedge $glbnet$domain_clock_pixel",
                "path": [{"type": "routing", "delay": 3, "from": {"cell": "x"}, "to": {"cell": "y"}}]}],
           "utilization": {"TRELLIS_COMB": {"used": 10, "available": 20}, "MULT18X18D": {"used": 1, "available": 2}}}
    clocks = {"pixel": 4.8e6, "kp": 75e6, "orimag": 100e6}
    p = parse_nextpnr_report(rep, clocks)
    assert p["clocks"]["kp"]["critical_path"] == {"from": "a.Q", "to": "z.D", "delay_ns": 14.28, "logic_levels": 0}
    assert p["clocks"]["pixel"]["critical_path"] is None          # the kp -> pixel path is not pixel's
    assert p["utilisation"] == {"LUT4": [10, 20], "DSP": [1, 2]}
    bad = timing_verdict(p["clocks"], clocks)
    assert len(bad) == 1 and bad[0].startswith("kp: 70.0 MHz < 75.0 MHz, path a.Q -> z.D")
    assert clock_domain_of("$glbnet$domain_clock_sync", {"sync": 1}) == "sync"
    assert clock_domain_of("$glbnet$harness.kp_clk", clocks) is None


def test_bad_requests_are_one_line_errors(tmp_path, cache):
    rc, _, se = run_cli("build", "--block", "nosuch", "--out", tmp_path / "x")
    assert rc == 2 and "unknown block" in se and "Traceback" not in se
    rc, _, se = run_cli("build", "--clock", "kp=abc", "--out", tmp_path / "x")
    assert rc == 2 and "--clock" in se and "Traceback" not in se
    rc, _, se = run_cli("build", "--block", "arbiter", "--descriptors", "--out", tmp_path / "x")
    assert rc == 2 and "--descriptors" in se
    with pytest.raises(SynthError, match="no clock for domain"):
        build(TwoDomains(), {"a": 90e6}, port_domains={"i": "a", "o": "b"})


def test_a_design_beyond_the_part_is_refused_with_what_it_needs():
    rpt = ("=== top ===\n   5 DP16KD\n\n=== design hierarchy ===\n  Count including submodules.\n"
           "      260   DP16KD\n       40   MULT18X18D\n    33615   LUT4\n    34502   TRELLIS_FF\n")
    cells = yosys_cells(rpt)
    assert cells == {"DP16KD": 260, "MULT18X18D": 40, "LUT4": 33615, "TRELLIS_FF": 34502}
    why = fit_refusal(cells, "LFE5UM5G-85F")
    assert "needs 260 DP16KD" in why and "has 208" in why and "no ECP5 holds it" in why
    assert fit_refusal({"DP16KD": 208, "MULT18X18D": 156}, "LFE5UM5G-85F") is None
    assert "ECP5 with more" in fit_refusal({"DP16KD": 150, "MULT18X18D": 10}, "LFE5U-45F")


def test_the_cache_key_ignores_source_locations_only():
    tools = {"yosys": "1"}
    a = {"top.il": b'  attribute \\src "hdl/x.py:10"\n  wire width 4 \\w\n'}
    b = {"top.il": b'  attribute \\src "hdl/x.py:11"\n  wire width 4 \\w\n'}
    c = {"top.il": b'  attribute \\src "hdl/x.py:10"\n  wire width 5 \\w\n'}
    assert cache_key(a, tools) == cache_key(b, tools)
    assert cache_key(a, tools) != cache_key(c, tools)
    assert cache_key(a, tools) != cache_key(a, {"yosys": "2"})
