"""Mutation testing of the RTL, one block at a time (docs/testing.md "Mutation testing").

    python -m tests.mutation [BLOCK ...] [--out DIR] [--children N] [--every K]

For each block (default: all of :data:`BLOCKS`) a copy of the project is made in ``DIR/BLOCK`` whose
``[tool.mutmut]`` mutates only that block's files and runs only that block's RTL-vs-golden tests under
pysim (``pytest -x``: a mutant is killed by its first failing test; every other setting is the root
``[tool.mutmut]``'s); then ``mutmut run`` and
``mutmut results --all true``. ``DIR/summary.json`` and the printed table give, per block, the mutants
killed, timed out (the test hung: also a detection), survived, and without a covering test. Survivors
are listed in ``DIR/BLOCK/survivors.txt`` with their diffs (``mutmut show``) to be read.

``--every K`` (2, 5 or 10) runs a systematic sample: the mutants whose number is a multiple of K (by
its last digit), for blocks too large to run whole in the time at hand; the summary says so.
``--every K --rest`` runs the other mutants, so that a sample and its rest together cover the block;
``--digits D`` the mutants whose number ends in one of the digits ``D`` (``--digits 5`` after an
``--every 10`` run: a second tenth). ``--names GLOB`` (repeatable) the mutants whose names match
(``mutmut run``'s own patterns, e.g. ``'*x_check_params__mutmut_*'``: one function's mutants, after an
edit renumbered them).

The root ``pyproject.toml``'s ``[tool.mutmut]`` runs every block in one ``mutmut run`` instead (slower:
every mutant then meets all the blocks' tests).

**Records.** ``tests/mutation/BLOCK.json`` (``--records DIR``; ``--no-record`` to leave them alone) is the
block's record of runs and of what its survivors were: each run appends its counts, its command line and
its survivors' names there, with ``review`` null until someone has read the survivors and filled in how
many were killed since by new tests, were dead code (removed) or are equivalent, the classes under
``equivalent`` and the faults under ``killed_since``. ``--docs FILE`` rewrites the scores and classes
that :func:`render` makes from the records between FILE's markers (docs/testing.md), without running
mutmut; ``tests/test_mutation_records.py`` checks that docs/testing.md is what the records render.
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import shlex
import shutil
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the blocks' records (one JSON file per block, :func:`record_run`, :func:`render`)
RECORDS = ROOT / "tests" / "mutation"

#: block -> (files mutated, pytest selection)
BLOCKS = {
    "arbiter": (["hdl/kp/arbiter.py"], ["tests/test_hdl_arbiter.py"]),
    "kpfifo": (["hdl/kp/fifo.py"], ["tests/test_hdl_kpfifo.py"]),
    "cordic": (["hdl/orimag/cordic.py"],
               ["tests/test_hdl_cordic.py", "tests/test_hdl_orimag.py", "tests/test_camera.py::"
                "test_cordic_bank_keeps_order_and_values", "-k", "not exhaustive and not verilator"]),
    "gauss": (["hdl/dog/gauss.py"], ["tests/test_hdl_dog.py", "-k", "filter"]),
    "cascade": (["hdl/dog/cascade.py"], ["tests/test_hdl_dog.py", "-k", "dog_block or decimator or subtractor"]),
    "kp": (["hdl/kp/core.py", "hdl/kp/refine.py", "hdl/kp/extremum.py", "hdl/kp/rowstore.py", "hdl/kp/multipliers.py",
            "hdl/kp/divider.py", "hdl/kp/counters.py"], ["tests/test_hdl_kp.py", "tests/test_hdl_kp_parts.py"]),
    # the descriptor engine's control and windows (sampled by tenths: tests/mutation/descriptor.json)
    "descriptor": (["hdl/descriptor/engine.py", "hdl/descriptor/window.py", "hdl/descriptor/queues.py",
                    "hdl/descriptor/sampler.py", "hdl/descriptor/accumulators.py", "hdl/descriptor/tables.py"],
                   ["tests/test_hdl_descriptor_engine.py", "tests/test_hdl_descriptor_parts.py"]),
    "peaks": (["hdl/descriptor/peaks.py"], ["tests/test_hdl_descriptor_peaks.py", "-k", "not verilator"]),
    "normalise": (["hdl/descriptor/normalise.py"], ["tests/test_hdl_descriptor_normalise.py", "-k", "not verilator"]),
}

COPY = ["golden", "hdl", "sim", "synth", "tests", "pyproject.toml", "README.md"]


def _config(root: dict, files, selection) -> str:
    """The root ``[tool.mutmut]`` with this block's files and tests (everything else as there)."""
    cfg = {**root, "only_mutate": list(files), "pytest_add_cli_args_test_selection": list(selection)}
    return "[tool.mutmut]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in cfg.items())


def prepare(block: str, out: Path) -> Path:
    files, selection = BLOCKS[block]
    d = out / block
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, d / name, ignore=shutil.ignore_patterns("__pycache__", "mutants"))
        else:
            shutil.copy2(src, d / name)
    text = (d / "pyproject.toml").read_text()
    root = tomllib.loads(text)["tool"]["mutmut"]
    start = text.index("\n[tool.mutmut]\n") + 1
    nxt = text.find("\n[", start + 1)
    rest = "" if nxt < 0 else text[nxt:]
    (d / "pyproject.toml").write_text(text[:start] + _config(root, files, selection) + rest)
    return d


def results(d: Path) -> dict[str, str]:
    r = subprocess.run(["mutmut", "results", "--all", "true"], cwd=d, capture_output=True, text=True)
    out = {}
    for line in r.stdout.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep and "__mutmut_" in name:
            out[name] = status
    return out


#: ``--every K``: the last digits of the mutants' numbers that a 1-in-K sample runs
SAMPLES = {1: "0123456789", 2: "02468", 5: "05", 10: "0"}


@dataclasses.dataclass(frozen=True)
class Selection:
    """Which mutants a run takes (the command line's ``--every``, ``--rest``, ``--digits``, ``--names``)."""
    every: int = 1
    rest: bool = False
    digits: str = ""
    names: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "names", tuple(self.names))      # a summary's JSON list, too

    def _digits(self) -> str:
        """The last digits of the mutants the run takes: ``digits``, or ``every``'s sample (its
        complement with ``rest``)."""
        if self.digits:
            return self.digits
        return "".join(d for d in SAMPLES[1] if d not in SAMPLES[self.every]) if self.rest else SAMPLES[self.every]

    def patterns(self) -> list[str]:
        """``mutmut run``'s mutant-name patterns (none: every mutant)."""
        if self.names:
            return list(self.names)
        ds = self._digits()
        return [] if set(ds) == set(SAMPLES[1]) else [f"*__mutmut_*[{ds}]"]

    def label(self) -> str:
        if self.names:
            return "names " + " ".join(self.names)
        if self.digits:
            return f"last digit in {self.digits}"
        if self.every == 1:
            return "all"
        return f"all but 1 in {self.every}" if self.rest else f"1 in {self.every}"


def run_block(block: str, out: Path, children: int, sel: Selection = Selection()) -> dict:
    d = prepare(block, out)
    t = time.time()
    with open(d / "run.log", "w") as log:
        subprocess.run(["mutmut", "run", "--max-children", str(children), *sel.patterns()],
                       cwd=d, stdout=log, stderr=subprocess.STDOUT)
    return report_block(block, d, sel, time.time() - t)


def report_block(block: str, d: Path, sel: Selection = Selection(), wall_s: float | None = None) -> dict:
    """The counts and survivors of a block's mutmut directory ``d`` (also after an interrupted run)."""
    every = results(d)
    res = {n: s for n, s in every.items() if s != "not checked"}
    counts = Counter(res.values())
    survivors = [n for n, s in res.items() if s not in ("killed", "timeout")]
    with open(d / "survivors.txt", "w") as f:
        for n in survivors:
            diff = subprocess.run(["mutmut", "show", n], cwd=d, capture_output=True, text=True).stdout
            lines = [ln for ln in diff.splitlines() if ln[:1] in "+-" and ln[:3] not in ("+++", "---")]
            f.write(f"{n}: {res[n]}\n" + "\n".join(lines) + "\n\n")
    pats = sel.patterns()
    chosen = [n for n in every if not pats or any(fnmatch.fnmatchcase(n, p) for p in pats)]
    return {"block": block, "files": BLOCKS[block][0], "mutants": len(res), "killed": counts["killed"],
            "timeout": counts["timeout"], "survived": counts["survived"], "no_tests": counts["no tests"],
            "other": {k: v for k, v in counts.items()
                      if k not in ("killed", "timeout", "survived", "no tests")},
            "sample": sel.label(),
            "wall_s": None if wall_s is None else round(wall_s, 1),
            # for the record (record_run): the block's mutants, whether the run checked all it chose, who survived
            "total": len(every), "complete": all(n in res for n in chosen), "survivors": survivors}


def command(block: str, sel: Selection = Selection()) -> str:
    """The command line that runs ``sel``'s mutants of ``block``."""
    args = ["python", "-m", "tests.mutation", block]
    if sel.every != 1:
        args += ["--every", str(sel.every)] + (["--rest"] if sel.rest else [])
    if sel.digits:
        args += ["--digits", sel.digits]
    for n in sel.names:
        args += ["--names", n]
    return shlex.join(args)


def parse_command(cmd: str) -> tuple[list[str], Selection]:
    """The blocks and :class:`Selection` of a ``python -m tests.mutation ...`` command line (``ValueError``
    if it is not one this module's parser takes)."""
    argv = shlex.split(cmd)
    if argv[:3] != ["python", "-m", "tests.mutation"]:
        raise ValueError(f"not a python -m tests.mutation command: {cmd!r}")
    try:
        a = _parser().parse_args(argv[3:])
    except SystemExit:
        raise ValueError(f"python -m tests.mutation refuses {cmd!r}") from None
    return a.blocks, Selection(a.every, a.rest, a.digits, tuple(a.names))


def record_run(res: dict, sel: Selection, records: Path = RECORDS) -> Path:
    """Append a run's counts to its block's record ``records/BLOCK.json`` (made if missing), ``review``
    null; a recount (``--report``) of the same selection replaces the last run if that is not yet reviewed."""
    block = res["block"]
    path = records / f"{block}.json"
    if path.exists():
        rec = json.loads(path.read_text())
    else:
        rec = {"block": block, "title": block, "files": BLOCKS[block][0], "tests": BLOCKS[block][1],
               "goal_met": False, "runs": [], "killed_since": [], "dead_code": [], "equivalent": [], "notes": []}
    run = {"command": command(block, sel), "selection": sel.label(), "complete": res["complete"],
           "mutants": res["total"], "killed": res["killed"], "timeout": res["timeout"],
           "survived": res["survived"], "no_tests": res["no_tests"]}
    if res["other"]:
        run["other"] = res["other"]
    run.update(review=None, survivors=res["survivors"])
    runs = rec["runs"]
    if runs and runs[-1]["command"] == run["command"] and runs[-1].get("review") is None:
        runs[-1] = run
    else:
        runs.append(run)
    records.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(rec, indent=1, ensure_ascii=False) + "\n")
    tmp.replace(path)
    return path


def load_records(records: Path = RECORDS) -> dict[str, dict]:
    """Every block's record, in :data:`BLOCKS`' order (blocks without one left out)."""
    return {b: json.loads((records / f"{b}.json").read_text()) for b in BLOCKS if (records / f"{b}.json").exists()}


def checked(run: dict) -> int:
    return run["killed"] + run["timeout"] + run["survived"] + sum(run.get("other", {}).values())


def score(run: dict) -> float:
    """(killed + timeout) / (killed + timeout + survived): a timeout is a mutant whose tests hung, a detection."""
    det = run["killed"] + run["timeout"]
    return det / max(1, det + run["survived"])


def _n(v) -> str:
    return "?" if v is None else f"{v:,}"


def render(records: dict[str, dict]) -> str:
    """The markdown of docs/testing.md's mutation scores and survivor classes, from the records."""
    out = ["| block (files) | run | mutants | checked | killed | timeout | survived | score "
           "| killed since | dead code | equivalent |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for b, rec in records.items():
        files = ", ".join(f"`{f}`" for f in rec["files"])
        for i, r in enumerate(rec["runs"]):
            head = f"{b} ({files})" if i == 0 else "the same"
            part = "" if r["complete"] else " (part)"
            rv = r.get("review")
            after = ["not reviewed"] * 3 if rv is None else [_n(rv[k]) for k in ("killed_since", "dead_code",
                                                                                   "equivalent")]
            nt = f" (+{r['no_tests']} no tests)" if r["no_tests"] else ""
            out.append(f"| {head} | `{r['command'].removeprefix('python -m tests.mutation ')}`{part} "
                       f"| {r['mutants']:,} | {checked(r):,}{nt} | {r['killed']:,} | {r['timeout']:,} "
                       f"| {r['survived']:,} | {100 * score(r):.1f} % | " + " | ".join(after) + " |")
    for b, rec in records.items():
        out += ["", f"#### {b}: {rec['title']}", "",
                "Every non-equivalent mutant killed: " + ("yes." if rec["goal_met"] else "not yet.")]
        for r in rec["runs"]:
            if not r["complete"] and r.get("part"):
                out += ["", f"`{r['command']}` checked part of its selection: {r['part']}."]
            if r.get("note"):
                out += ["", f"`{r['command']}`: {r['note']}."]
        if rec["killed_since"]:
            out += ["", "Killed since by new tests:", ""]
            out += [f"* {k['fault']}" + (" (" + ", ".join(f"`{t}`" for t in k["tests"]) + ")" if k["tests"] else "")
                    for k in rec["killed_since"]]
        if rec["dead_code"]:
            out += ["", "Dead code, removed:", ""]
            out += [f"* {d['what']}" + ("" if d["count"] is None else f" ({d['count']})") for d in rec["dead_code"]]
        for g in rec["equivalent"]:
            cmds = ", ".join(f"`{rec['runs'][i]['command'].removeprefix('python -m tests.mutation ')}`"
                             for i in g["runs"])
            out += ["", f"Equivalent survivors of {cmds}:", ""]
            out += [f"* {c['class']}" + ("" if c["count"] is None else f" ({c['count']})") + f": {c['reason']}"
                    for c in g["classes"]]
        for note in rec["notes"]:
            out += ["", note]
    return "\n".join(out) + "\n"


#: docs/testing.md's markers around :func:`render`'s text
BEGIN, END = "<!-- mutation records: begin (python -m tests.mutation --docs docs/testing.md) -->", \
    "<!-- mutation records: end -->"


def rendered_section(text: str) -> str:
    """The text between the markers (``ValueError`` if they are missing)."""
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise ValueError("no mutation-records markers")
    return text[i + len(BEGIN):j].strip("\n") + "\n"


def write_docs(path: Path, records: dict[str, dict]) -> None:
    text = path.read_text()
    rendered_section(text)
    i, j = text.find(BEGIN) + len(BEGIN), text.find(END)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text[:i] + "\n" + render(records) + text[j:])
    tmp.replace(path)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tests.mutation", description=__doc__.splitlines()[0])
    p.add_argument("blocks", nargs="*", metavar="BLOCK", help=f"default: {' '.join(BLOCKS)}")
    p.add_argument("--out", type=Path, default=ROOT / "mutation")
    p.add_argument("--children", type=int, default=2)
    p.add_argument("--every", type=int, default=1, choices=sorted(SAMPLES),
                   help="run only the mutants whose number is a multiple of K")
    p.add_argument("--rest", action="store_true",
                   help="with --every K: run the mutants that --every K leaves out instead")
    p.add_argument("--digits", default="",
                   help="run only the mutants whose number ends in one of these digits (e.g. 5: a tenth)")
    p.add_argument("--names", action="append", default=[], metavar="GLOB",
                   help="run only the mutants whose names match (repeatable; mutmut's patterns)")
    p.add_argument("--report", action="store_true",
                   help="only recount the blocks already run in DIR (no mutmut run)")
    p.add_argument("--records", type=Path, default=RECORDS,
                   help="the blocks' record files, BLOCK.json (default: tests/mutation)")
    p.add_argument("--no-record", action="store_true", help="do not append the runs to the records")
    p.add_argument("--docs", type=Path, metavar="FILE",
                   help="only rewrite FILE's mutation section from the records (no mutmut run)")
    return p


def main(argv=None) -> int:
    p = _parser()
    a = p.parse_args(argv)
    if a.docs is not None:
        try:
            write_docs(a.docs, load_records(a.records))
        except (OSError, ValueError) as e:
            p.error(f"cannot rewrite {a.docs}: {e}")
        print(f"rewrote {a.docs}'s mutation section from {a.records}")
        return 0
    if a.rest and a.every == 1:
        p.error("--rest needs --every 2, 5 or 10")
    if a.digits and (not a.digits.isdigit() or a.rest or a.every != 1):
        p.error("--digits takes digits (e.g. 5 or 137), without --every or --rest")
    if a.names and (a.digits or a.rest or a.every != 1):
        p.error("--names selects mutants by name, without --digits, --every or --rest")
    given = Selection(a.every, a.rest, a.digits, tuple(a.names))
    unknown = [b for b in a.blocks if b not in BLOCKS]
    if unknown:
        p.error(f"unknown block {unknown[0]!r} (blocks: {', '.join(BLOCKS)})")
    if shutil.which("mutmut") is None:
        p.error("mutmut not installed: pip install -e '.[dev]'")
    a.out.mkdir(parents=True, exist_ok=True)
    summary_path = a.out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    for b in a.blocks or list(BLOCKS):
        if a.report:
            if not (a.out / b / "mutants").is_dir():
                continue
            # the sample a recount describes is the one its run recorded
            prev = summary.get(b, {})
            sel = Selection(**{f.name: prev.get(f.name, getattr(given, f.name)) for f in dataclasses.fields(given)})
            res = report_block(b, a.out / b, sel, prev.get("wall_s"))
        else:
            sel = given
            print(f"{b}: mutating {' '.join(BLOCKS[b][0])} ...", flush=True)
            res = run_block(b, a.out, a.children, sel)
        if not a.no_record:
            print(f"{b}: recorded in {record_run(res, sel, a.records)}", flush=True)
        res.update(dataclasses.asdict(sel), names=list(sel.names))
        # re-read: another run may have written its blocks meanwhile
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
        summary[b] = res
        summary_path.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"{'block':<8} {'mutants':>7} {'killed':>7} {'timeout':>7} {'survived':>8} {'no tests':>8}  score   sample")
    for r in summary.values():
        det = r["killed"] + r["timeout"]
        tested = det + r["survived"]
        print(f"{r['block']:<8} {r['mutants']:>7} {r['killed']:>7} {r['timeout']:>7} {r['survived']:>8} "
              f"{r['no_tests']:>8}  {100 * det / max(1, tested):5.1f} %  {r.get('sample', 'all')}")
    print(f"survivors: {a.out}/BLOCK/survivors.txt; summary: {summary_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
