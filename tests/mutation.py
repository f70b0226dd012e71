"""Mutation testing of the RTL, one block at a time (README "Mutation testing").

    python -m tests.mutation [BLOCK ...] [--out DIR] [--children N] [--every K]

For each block (default: all of :data:`BLOCKS`) a copy of the project is made in ``DIR/BLOCK`` whose
``[tool.mutmut]`` mutates only that block's files and runs only that block's RTL-vs-golden tests under
pysim (``pytest -x``: a mutant is killed by its first failing test; every other setting is the root
``[tool.mutmut]``'s); then ``mutmut run`` and
``mutmut results --all true``. ``DIR/summary.json`` and the printed table give, per block, the mutants
killed, timed out (the test hung: also a detection), survived, and without a covering test. Survivors
are listed in ``DIR/BLOCK/survivors.txt`` with their diffs (``mutmut show``) for the README's review.

``--every K`` (2, 5 or 10) runs a systematic sample: the mutants whose number is a multiple of K (by
its last digit), for blocks too large to run whole in the time at hand; the summary says so.
``--every K --rest`` runs the other mutants, so that a sample and its rest together cover the block;
``--digits D`` the mutants whose number ends in one of the digits ``D`` (``--digits 5`` after an
``--every 10`` run: a second tenth). ``--names GLOB`` (repeatable) the mutants whose names match
(``mutmut run``'s own patterns, e.g. ``'*x_check_params__mutmut_*'``: one function's mutants, after an
edit renumbered them).

The root ``pyproject.toml``'s ``[tool.mutmut]`` runs every block in one ``mutmut run`` instead (slower:
every mutant then meets all the blocks' tests).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: block -> (files mutated, pytest selection)
BLOCKS = {
    "arbiter": (["hdl/kp/arbiter.py"], ["tests/test_hdl_arbiter.py"]),
    "kpfifo": (["hdl/kp/fifo.py"], ["tests/test_hdl_kpfifo.py"]),
    "cordic": (["hdl/orimag/cordic.py"],
               ["tests/test_hdl_cordic.py", "tests/test_hdl_orimag.py", "tests/test_camera.py::"
                "test_cordic_bank_keeps_order_and_values", "-k", "not exhaustive and not verilator"]),
    "gauss": (["hdl/dog/gauss.py"], ["tests/test_hdl_dog.py", "-k", "filter"]),
    "cascade": (["hdl/dog/cascade.py"], ["tests/test_hdl_dog.py", "-k", "dog_block or decimator or subtractor"]),
    "kp": (["hdl/kp/core.py", "hdl/kp/refine.py", "hdl/kp/extremum.py"], ["tests/test_hdl_kp.py"]),
    # the descriptor engine's control and windows (README "Mutation testing": sampled by tenths)
    "descriptor": (["hdl/descriptor/engine.py", "hdl/descriptor/window.py"],
                   ["tests/test_hdl_descriptor_engine.py"]),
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
    res = {n: s for n, s in results(d).items() if s != "not checked"}
    counts = Counter(res.values())
    survivors = [n for n, s in res.items() if s not in ("killed", "timeout")]
    with open(d / "survivors.txt", "w") as f:
        for n in survivors:
            diff = subprocess.run(["mutmut", "show", n], cwd=d, capture_output=True, text=True).stdout
            lines = [ln for ln in diff.splitlines() if ln[:1] in "+-" and ln[:3] not in ("+++", "---")]
            f.write(f"{n}: {res[n]}\n" + "\n".join(lines) + "\n\n")
    return {"block": block, "files": BLOCKS[block][0], "mutants": len(res), "killed": counts["killed"],
            "timeout": counts["timeout"], "survived": counts["survived"], "no_tests": counts["no tests"],
            "other": {k: v for k, v in counts.items()
                      if k not in ("killed", "timeout", "survived", "no tests")},
            "sample": sel.label(),
            "wall_s": None if wall_s is None else round(wall_s, 1)}


def main(argv=None) -> int:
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
    a = p.parse_args(argv)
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
