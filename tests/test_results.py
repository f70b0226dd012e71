"""``siftrtl results``: markdown tables from the JSON reports of reproduce, evaluate, synth and build,
each headed by the command that made the report (stored, or rebuilt from the report); bad input is one
line and exit 2 with nothing written."""

import json

import pytest

import sim.experiments.tables as tables
from golden.config import PRESETS, SiftConfig
from sim.cli import main
from sim.cli import results as res


def _write(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def build_report(**kw):
    r = {"design": "kp (kp clock)", "board": "ulx3s-85", "device": "LFE5U-85F-6BG381", "seed": 3,
         "place_only": True, "block": "kp", "preset": "default", "descriptors": False,
         "clocks": {"sync": {"target_mhz": 75.0, "fmax_mhz": 80.5, "slack_ns": 0.5,
                             "critical_path": {"from": "a.Q", "to": "b.D", "delay_ns": 12.1, "logic_levels": 7}}},
         "utilisation": {"LUT4": [1000, 83640], "EBR": [10, 208]},
         "tools": {"yosys": "Yosys 0.71"}, "cache_key": "0123abcd", "timing_met": True}
    r.update(kw)
    return r


def estimate_report():
    row = {"block": "kpfifo", "aluts": 1234, "registers": 567, "ram_bits": 8192, "m512": 0, "m4k": 2, "mram": 0,
           "mult18": 0.0, "pct": {"aluts": 2.55, "registers": 1.17, "ram_bits": 0.32, "mult18": 0.0}}
    dev = {"device": "EP2S60F672C3", "fits": True,
           "resources": {"aluts": {"used": 1234, "available": 48352, "fits": True},
                         "m4k": {"used": 2, "available": 255, "fits": True}}}
    return {"device": "EP2S60F672C3", "family": "Stratix II", "model": "yosys synth_intel_alm",
            "capacity": {"aluts": 48352, "ram_bits": 2544192, "mult18": 144},
            "config": {"width": 640, "height": 480, "octaves": 3, "scales": 6},
            "blocks": [row], "total": row, "skipped": {},
            "fit": {"smallest": "EP2S60F672C3", "devices": [dev]}}


def _run(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err.strip().splitlines()


def test_build_report_table_headed_by_its_rebuilt_command(tmp_path, capsys):
    d = tmp_path / "b"
    _write(d / "report.json", build_report())
    md = tmp_path / "r.md"
    rc, out, err = _run(capsys, ["results", str(d), "--out", str(md)])
    assert rc == 0 and not err and "wrote" in out
    text = md.read_text()
    cmd = f"siftrtl build --board ulx3s-85 --block kp --seed 3 --place-only --out {d}"
    assert f"### `{cmd}`" in text and "rebuilt from what it records" in text
    assert "| sync | 75 | 80.50 | 0.500 | `a.Q` -> `b.D` | 12.1 | 7 |" in text
    assert "| EBR | 10 | 208 | 4.8 % |" in text and "timing met" in text
    # the regeneration block: the report's command, then this command
    block = text.split("```sh\n", 1)[1].split("\n```", 1)[0].splitlines()
    assert block == [cmd, f"siftrtl results {d} --out {md}"]


def test_missed_timing_and_a_stored_command(tmp_path, capsys):
    r = build_report(command=["siftrtl", "build", "--block", "kp", "--seed", "3", "--router", "router1"],
                     timing_met=None)
    r["clocks"]["sync"]["slack_ns"] = -1.25
    p = _write(tmp_path / "report.json", r)
    rc, out, _ = _run(capsys, ["results", str(p)])
    assert rc == 0
    assert "### `siftrtl build --block kp --seed 3 --router router1`" in out and "rebuilt" not in out
    assert "timing **missed**" in out and "| -1.250 |" in out


def test_build_reports_in_the_cache_get_no_out_option(tmp_path, monkeypatch):
    monkeypatch.setenv("SIFTRTL_CACHE", str(tmp_path))
    p = _write(tmp_path / "build" / "0123abcd" / "report.json", build_report())
    cmd, stored = res.command_of("build", json.loads(p.read_text()), str(p))
    assert cmd == "siftrtl build --board ulx3s-85 --block kp --seed 3 --place-only" and not stored
    assert "build cache entry" in res.render(res.load_report(p))
    assert "build cache entry" not in res.render(res.load_report(_write(tmp_path / "b" / "report.json",
                                                                        build_report())))


def test_configuration_options_are_rebuilt():
    paper = SiftConfig(**PRESETS["paper"]).summary()
    assert res.config_args(paper) == ["--preset", "paper"]
    assert res.config_args(SiftConfig().summary()) == []
    wide = SiftConfig(width=640, height=480, contrast_threshold=4).summary()
    assert res.config_args(wide, "default") == ["--set", "width=640", "--set", "height=480",
                                                 "--set", "contrast_threshold=4"]
    assert res.config_args(None, "vga") == ["--preset", "vga"]


def test_synth_estimate_tables(tmp_path, capsys):
    d = tmp_path / "s"
    _write(d / "estimate.json", estimate_report())
    rc, out, _ = _run(capsys, ["results", str(d)])
    assert rc == 0
    assert (f"### `siftrtl synth --estimate --block kpfifo --no-plan --set width=640 --set height=480 --out {d}`"
            in out)
    assert "| kpfifo | 1,234 (2.5 %) | 567 (1.2 %) | 8,192 (0.3 %) | 0 | 2 | 0 | 0 (0.0 %) |" in out
    assert "| EP2S60F672C3 | 1,234/48,352 | 2/255 | yes |" in out and "Smallest Stratix II that holds it" in out
    e = estimate_report()
    e["blocks"].append(dict(e["blocks"][0], block="top"))
    e["total"] = dict(e["blocks"][0], block="top", aluts=2000)
    e["fit"]["devices"][0]["resources"]["io"] = {"used": 900, "available": 492, "fits": True, "virtual_pins": True}
    _write(d / "estimate.json", e)
    rc, out, _ = _run(capsys, ["results", str(d)])
    assert "### `siftrtl synth --estimate --no-plan --set width=640" in out
    assert "| **total** (top) | 2,000 (2.5 %) |" in out and "| 900/492 (virtual pins) | yes |" in out


def test_reproduce_section_demotes_the_reports_own_headings(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(tables, "markdown", lambda r: "# its title\n\nGenerated.\n\n## Side by side\n\n| a |\n")
    d = tmp_path / "rep"
    _write(d / "report.json", {"paper_published": {}, "throughput": {"320x240": {}}, "quick": True})
    rc, out, _ = _run(capsys, ["results", str(d)])
    assert rc == 0
    assert f"### `siftrtl reproduce --quick --out {d}`" in out
    assert "#### Side by side" in out and "its title" not in out and "| a |" in out


def test_sections_come_in_one_order(tmp_path, capsys):
    b = _write(tmp_path / "b" / "report.json", build_report())
    s = _write(tmp_path / "s" / "estimate.json", estimate_report())
    rc, out, _ = _run(capsys, ["results", str(b), str(s)])
    assert rc == 0
    assert out.index("## Stratix II area estimate") < out.index("## ECP5 place and route")
    assert out.startswith("# Results\n")


def test_a_real_quick_evaluate_run(tmp_path, capsys):
    """``siftrtl evaluate --quick`` (4 pairs of the development set, seconds): its JSON as results reads it."""
    ev = tmp_path / "e.json"
    assert main(["evaluate", "--quick", "--json", str(ev)]) == 0
    capsys.readouterr()
    rc, out, _ = _run(capsys, ["results", str(ev)])
    assert rc == 0
    assert f"### `siftrtl evaluate --quick --json {ev}`" in out
    assert "| method | ratio |" in out and "| golden | 0.6 |" in out and "| OpenCV | 0.8 |" in out
    assert "| rot30 |" in out and "| camera |" in out


@pytest.mark.parametrize("case, needle", [
    ("missing", "no such file"),
    ("empty dir", "no report.json or estimate.json"),
    ("not json", "not a JSON report"),
    ("binary", "not a JSON report"),
    ("a list", "not a report of siftrtl reproduce, evaluate, synth, build"),
    ("other keys", "not a report of siftrtl"),
    ("clock without target", "not a complete siftrtl build report"),
    ("utilisation not pairs", "not a complete siftrtl build report"),
    ("estimate without rows", "not a complete siftrtl synth report"),
])
def test_bad_reports_are_one_line_and_write_nothing(tmp_path, capsys, case, needle):
    good = _write(tmp_path / "good" / "report.json", build_report())
    bad = tmp_path / "bad.json"
    if case == "empty dir":
        bad = tmp_path / "empty"
        bad.mkdir()
    elif case == "not json":
        _write(bad, "{not json")
    elif case == "binary":
        bad.write_bytes(b"\xff\xfe\x00")
    elif case == "a list":
        _write(bad, [1, 2])
    elif case == "other keys":
        _write(bad, {"design": "x"})
    elif case == "clock without target":
        _write(bad, build_report(clocks={"sync": {"fmax_mhz": 1.0}}))
    elif case == "utilisation not pairs":
        _write(bad, build_report(utilisation={"LUT4": 5}))
    elif case == "estimate without rows":
        e = estimate_report()
        e["blocks"] = [{"block": "x"}]
        _write(bad, e)
    md = tmp_path / "r.md"
    md.write_text("before")
    rc, out, err = _run(capsys, ["results", str(good), str(bad), "--out", str(md)])
    assert rc == 2 and not out
    assert len(err) == 1 and err[0].startswith("siftrtl: error:") and needle in err[0], err
    assert md.read_text() == "before"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_unwritable_output_is_refused_before_reading(tmp_path, capsys):
    rc, out, err = _run(capsys, ["results", str(tmp_path / "missing.json"), "--out", str(tmp_path / "no" / "r.md")])
    assert rc == 2 and len(err) == 1 and "r.md" in err[0] and "missing.json" not in err[0]


def test_a_failed_write_leaves_the_old_page(tmp_path, capsys, monkeypatch):
    good = _write(tmp_path / "good" / "report.json", build_report())
    md = tmp_path / "r.md"
    md.write_text("before")
    real = type(md).write_text

    def half(self, text, *a, **k):
        real(self, text[:20])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(type(md), "write_text", half)
    rc, out, err = _run(capsys, ["results", str(good), "--out", str(md)])
    monkeypatch.undo()
    assert rc == 2 and len(err) == 1 and "No space left" in err[0], err
    assert md.read_text() == "before"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good", "r.md"]
