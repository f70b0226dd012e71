"""The mutation records (tests/mutation/BLOCK.json, written by ``python -m tests.mutation``) are consistent
data: every block of :data:`tests.mutation.BLOCKS` has one, its files exist, its commands are ones the
tool takes and select what the record says, its counts add up, the tests it names exist; and
docs/testing.md's mutation section is exactly what :func:`tests.mutation.render` makes of them."""

import json
import re

import pytest

from tests import mutation as mu

RECORDS = mu.load_records()
DOCS = mu.ROOT / "docs" / "testing.md"
COUNTS = ("mutants", "killed", "timeout", "survived", "no_tests")
REVIEW = ("killed_since", "dead_code", "equivalent")


def _test_names() -> set[str]:
    src = "".join(p.read_text() for p in (mu.ROOT / "tests").glob("test_*.py"))
    return set(re.findall(r"^def (test_\w+)\(", src, re.M))


def test_every_block_has_a_record():
    assert sorted(RECORDS) == sorted(mu.BLOCKS)
    assert sorted(p.stem for p in mu.RECORDS.glob("*.json")) == sorted(mu.BLOCKS)


@pytest.mark.parametrize("block", sorted(mu.BLOCKS))
def test_record_names_the_blocks_files_and_tests(block):
    rec = RECORDS[block]
    files, selection = mu.BLOCKS[block]
    assert rec["block"] == block and rec["files"] == files and rec["tests"] == selection
    missing = [f for f in rec["files"] + [t.split("::")[0] for t in selection if t.startswith("tests/")]
               if not (mu.ROOT / f).is_file()]
    assert not missing, f"{block}: the record names files that do not exist: {missing}"


@pytest.mark.parametrize("block", sorted(mu.BLOCKS))
def test_runs_are_commands_the_tool_takes(block):
    for r in RECORDS[block]["runs"]:
        blocks, sel = mu.parse_command(r["command"])
        assert blocks == [block], r["command"]
        assert sel.label() == r["selection"], r["command"]
        assert mu.command(block, sel) == r["command"], "not in the tool's own spelling"


@pytest.mark.parametrize("block", sorted(mu.BLOCKS))
def test_counts_add_up(block):
    rec = RECORDS[block]
    for r in rec["runs"]:
        assert all(isinstance(r[k], int) and r[k] >= 0 for k in COUNTS), r["command"]
        assert mu.checked(r) + r["no_tests"] <= r["mutants"], r["command"]
        rv = r["review"]
        if rv is not None:
            known = [rv[k] for k in REVIEW if rv[k] is not None]
            assert sum(known) <= r["survived"], r["command"]
            if len(known) == len(REVIEW):
                assert sum(known) == r["survived"], f"{r['command']}: the review does not account for every survivor"
        if rec["goal_met"]:
            assert rv is not None, f"{block}: goal met, but {r['command']} is not reviewed"
    for g in rec["equivalent"]:
        assert g["runs"] and all(0 <= i < len(rec["runs"]) for i in g["runs"])
        total = [rec["runs"][i]["review"]["equivalent"] for i in g["runs"]]
        counts = [c["count"] for c in g["classes"] if c["count"] is not None]
        assert all(c["class"] and c["reason"] for c in g["classes"])
        if None not in total:
            assert sum(counts) <= sum(total), f"{block}: more equivalent mutants classed than the runs had"


def test_named_tests_exist():
    names = _test_names()
    missing = {(b, t) for b, rec in RECORDS.items() for k in rec["killed_since"] for t in k["tests"] if t not in names}
    assert not missing, f"records name tests that do not exist: {sorted(missing)}"


def test_docs_are_what_the_records_render():
    text = DOCS.read_text()
    assert mu.rendered_section(text) == mu.render(RECORDS), (
        "docs/testing.md's mutation section is stale: python -m tests.mutation --docs docs/testing.md")


def test_docs_rewrite_from_the_command_line(tmp_path):
    doc = tmp_path / "t.md"
    doc.write_text(f"# T\n\n{mu.BEGIN}\nold\n{mu.END}\n\nafter\n")
    assert mu.main(["--docs", str(doc), "--records", str(mu.RECORDS)]) == 0
    text = doc.read_text()
    assert mu.rendered_section(text) == mu.render(RECORDS) and text.endswith(f"{mu.END}\n\nafter\n")
    doc.write_text("no markers\n")
    with pytest.raises(SystemExit):
        mu.main(["--docs", str(doc)])
    assert doc.read_text() == "no markers\n"


def _result(block, survived=("m.x__mutmut_3",), **kw):
    return {"block": block, "killed": 5, "timeout": 1, "survived": len(survived), "no_tests": 0, "other": {},
            "total": 40, "complete": True, "survivors": list(survived), **kw}


def test_a_run_appends_to_its_record(tmp_path):
    sel = mu.Selection(every=10)
    path = mu.record_run(_result("arbiter"), sel, tmp_path)
    rec = json.loads(path.read_text())
    assert path == tmp_path / "arbiter.json" and rec["files"] == mu.BLOCKS["arbiter"][0]
    run = rec["runs"][0]
    assert run["command"] == "python -m tests.mutation arbiter --every 10" and run["selection"] == "1 in 10"
    assert (run["mutants"], run["killed"], run["timeout"], run["survived"]) == (40, 5, 1, 1)
    assert run["review"] is None and run["survivors"] == ["m.x__mutmut_3"]
    # a recount of the same, unreviewed run replaces it; a reviewed one stays and the new run is appended
    mu.record_run(_result("arbiter", survived=()), sel, tmp_path)
    rec = json.loads(path.read_text())
    assert len(rec["runs"]) == 1 and rec["runs"][0]["survived"] == 0
    rec["runs"][0]["review"] = {"killed_since": 0, "dead_code": 0, "equivalent": 0}
    path.write_text(json.dumps(rec))
    mu.record_run(_result("arbiter"), sel, tmp_path)
    mu.record_run(_result("arbiter", complete=False), mu.Selection(names=("*f__mutmut_*",)), tmp_path)
    runs = json.loads(path.read_text())["runs"]
    assert [r["review"] is None for r in runs] == [False, True, True]
    assert runs[2]["command"] == "python -m tests.mutation arbiter --names '*f__mutmut_*'" and not runs[2]["complete"]
    assert mu.parse_command(runs[2]["command"])[1] == mu.Selection(names=("*f__mutmut_*",))


def test_report_block_says_what_the_run_left_unchecked(tmp_path, monkeypatch):
    status = {"a.f__mutmut_1": "killed", "a.f__mutmut_2": "survived", "a.f__mutmut_10": "not checked",
              "a.f__mutmut_20": "timeout", "a.f__mutmut_30": "not checked"}
    monkeypatch.setattr(mu, "results", lambda d: status)
    monkeypatch.setattr(mu.subprocess, "run", lambda *a, **k: type("R", (), {"stdout": ""})())
    res = mu.report_block("arbiter", tmp_path, mu.Selection(every=10))
    assert (res["total"], res["mutants"], res["survivors"], res["complete"]) == (5, 3, ["a.f__mutmut_2"], False)
    status["a.f__mutmut_10"] = status["a.f__mutmut_30"] = "killed"
    assert mu.report_block("arbiter", tmp_path, mu.Selection(every=10))["complete"]
