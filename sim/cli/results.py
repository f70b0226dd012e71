"""``siftrtl results``: one markdown page of tables from the JSON reports the other commands write.

    siftrtl results REPORT... [--out FILE]

A REPORT is a JSON file, or a directory holding ``report.json`` (``siftrtl reproduce``, ``siftrtl build``)
or ``estimate.json`` (``siftrtl synth --estimate``); ``siftrtl evaluate --json OUT`` writes its own file.
The kind of each report is told from its keys. The page has a section per kind (reproduce, evaluate,
synth, build) and, in it, a table or two per report, headed by the command that produced the report: the
report's ``command`` when it stores one, otherwise the command rebuilt from what the report records
(board, block, seed, preset and ``--set`` options of its configuration, ...), marked as rebuilt. At the top
the page lists those commands and the ``siftrtl results`` command that made it, which regenerate it.

A report that is missing, not JSON, not one of these four kinds or lacking what its kind needs is one
line ``siftrtl: error: ...`` and exit status 2, before anything is written; the page is written through
:func:`synth.files.atomic_output`, so it is complete or untouched.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shlex
import sys

from golden.config import DEFAULT, PRESETS, SiftConfig
from synth.build import cache_dir

from ..io import UserError, atomic_output, check_writable

__all__ = ["add_parsers", "cmd_results", "load_report", "kind_of", "command_of", "render", "KINDS"]

#: Report kinds, in the page's order, with the keys that tell each apart.
KINDS = {"reproduce": ("paper_published", "throughput"), "evaluate": ("pairs", "average", "settings"),
         "synth": ("blocks", "capacity", "model"), "build": ("clocks", "utilisation", "device")}
#: The file names a directory argument is searched for.
DIR_REPORTS = ("report.json", "estimate.json")
TITLES = {"reproduce": "Reproduction (`siftrtl reproduce`)", "evaluate": "Accuracy (`siftrtl evaluate`)",
          "synth": "Stratix II area estimate (`siftrtl synth --estimate`)",
          "build": "ECP5 place and route (`siftrtl build`)"}


def add_parsers(sub) -> None:
    r = sub.add_parser("results", help="markdown tables from the JSON reports of reproduce, evaluate, synth "
                                       "and build (e.g. docs/results.md)",
                       description=__doc__.splitlines()[0])
    r.add_argument("reports", nargs="+", metavar="REPORT",
                   help="a report JSON file, or a directory with report.json or estimate.json")
    r.add_argument("--out", metavar="FILE", help="write the page here (default: standard output)")
    r.set_defaults(func=cmd_results)


def cmd_results(args) -> int:
    if args.out:
        check_writable(args.out)
    reports = [rep for path in args.reports for rep in load_report(path)]
    me = _join(["siftrtl", "results", *args.reports] + (["--out", args.out] if args.out else []))
    text = render(reports, me)
    if args.out:
        with atomic_output(args.out) as tmp:
            pathlib.Path(tmp).write_text(text)
        print(f"wrote {args.out} from {len(reports)} report{'s' * (len(reports) != 1)}")
    else:
        sys.stdout.write(text)
    return 0


# ------------------------------------------------------------------------------------------- reading
def load_report(path) -> list[tuple[str, str, dict]]:
    """``(path, kind, report)`` of a report file, or of the reports in a directory (UserError if none)."""
    p = pathlib.Path(path)
    if p.is_dir():
        files = [p / n for n in DIR_REPORTS if (p / n).is_file()]
        if not files:
            raise UserError(f"{path}: no {' or '.join(DIR_REPORTS)} in this directory")
    elif p.exists():
        files = [p]
    else:
        raise UserError(f"{path}: no such file or directory")
    out = []
    for f in files:
        try:
            r = json.loads(f.read_text())
        except OSError as e:
            raise UserError(f"{f}: cannot read ({e.strerror or e})") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise UserError(f"{f}: not a JSON report ({e})") from None
        kind = kind_of(r)
        if kind is None:
            raise UserError(f"{f}: not a report of siftrtl {', '.join(KINDS)} (none of their keys)")
        out.append((str(f), kind, r))
    return out


def kind_of(r) -> str | None:
    if not isinstance(r, dict):
        return None
    return next((k for k, keys in KINDS.items() if all(x in r for x in keys)), None)


# ------------------------------------------------------------------------------------------ commands
def _show(path) -> str:
    """``path`` with the home directory written ``~`` (the page names no machine's home)."""
    p, home = str(path), str(pathlib.Path.home())
    return "~" + p[len(home):] if home not in ("", "/") and (p == home or p.startswith(home + "/")) else p


def _join(argv) -> str:
    """A shell command line of ``argv``; a leading ``~/`` is left for the shell to expand."""
    def q(a):
        a = _show(a)
        return "~/" + shlex.quote(a[2:]) if a.startswith("~/") else shlex.quote(a)
    return " ".join(q(str(a)) for a in argv)


def _out_args(kind: str, path: str) -> list[str]:
    """The output option that writes a report where ``path`` is (none for a build's cache entry)."""
    p = pathlib.Path(path)
    if kind == "evaluate":
        return ["--json", path]
    if kind == "build" and p.parent.parent.resolve() == cache_dir().resolve():
        return []
    return ["--out", str(p.parent)]


def _value(v) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, (list, tuple)):
        return ",".join(_value(x) for x in v)
    return str(v)


def config_args(summary: dict | None, preset: str | None = None) -> list[str]:
    """``--preset NAME`` and ``--set KEY=VALUE`` options that make a configuration whose summary is
    ``summary`` (the fields it records; a preset given by the report, or else the closest one)."""
    if not summary:
        return ["--preset", preset] if preset and preset != "default" else []
    fields = [f.name for f in dataclasses.fields(SiftConfig) if f.name in summary]

    def diff(name):
        ref = SiftConfig(**PRESETS[name]).summary() if name in PRESETS else SiftConfig().summary()
        return [k for k in fields if _value(ref.get(k)) != _value(summary[k])]

    names = [preset] if preset else ["default", *[n for n in PRESETS if n != "default"]]
    best = min(names, key=lambda n: len(diff(n)))
    out = ["--preset", best] if best != "default" else []
    for k in diff(best):
        out += ["--set", f"{k}={_value(summary[k])}"]
    return out


def _build_command(r: dict) -> list[str]:
    design = str(r.get("design", ""))
    block = r.get("block") or (design.split()[0] if design else "top")
    cmd = ["siftrtl", "build", "--board", r["board"]]
    if block != "top":
        cmd += ["--block", block]
    if r.get("descriptors") or "with descriptors" in design:
        cmd.append("--descriptors")
    cmd += ["--seed", str(r["seed"])]
    if r.get("place_only"):
        cmd.append("--place-only")
    return cmd + config_args(r.get("config"), r.get("preset"))


def _synth_command(r: dict) -> list[str]:
    blocks = [b["block"] for b in r["blocks"]]
    block = "top" if "top" in blocks or len(blocks) > 1 else blocks[0]
    cmd = ["siftrtl", "synth", "--estimate"]
    if any("fmax_mhz_ecp5" in b for b in r["blocks"]):
        cmd.append("--fmax")
    if block != "top":
        cmd += ["--block", block]
    if "plan_device" not in r:
        cmd.append("--no-plan")
    cfg = r.get("config", {})
    return cmd + [a for k in ("width", "height", "octaves", "scales") if k in cfg
                  and cfg[k] != _default(k) for a in ("--set", f"{k}={cfg[k]}")]


def _default(key):
    return getattr(DEFAULT, key)


def _evaluate_command(r: dict) -> list[str]:
    # heavy: kept off `siftrtl --help`: sim.experiments.datasets, .evaluate (skimage)
    from ..experiments.datasets import DEV_IMAGES, TEST_IMAGES
    from ..experiments.evaluate import RATIOS

    cmd = ["siftrtl", "evaluate"] + (["--set-name", r["set"]] if r["set"] != "dev" else [])
    # the images and transforms cmd_evaluate's --quick takes
    known = DEV_IMAGES if r["set"] == "dev" else (*TEST_IMAGES, "motorcycle")
    quick = ["rot30", "scale0.8"] if r["set"] == "dev" else ["rot25", "persp", "lowlight"]
    images = list(r["per_image"])
    if images == list(known[:2]) and sorted(r["per_transform"]) == sorted(quick):
        cmd.append("--quick")
    elif set(images) != set(known):
        cmd += ["--images", *images]
    ratios = [float(x) for x in r["settings"]["ratios"]]
    if ratios != [float(x) for x in RATIOS]:
        for x in ratios:
            cmd += ["--ratio", f"{x:g}"]
    return cmd + config_args(r["settings"].get("config"))


def _reproduce_command(r: dict) -> list[str]:
    return (["siftrtl", "reproduce"] + (["--quick"] if r.get("quick") else [])
            + (["--hd"] if "1280x720" in r.get("throughput", {}) else []))


REBUILD = {"build": _build_command, "synth": _synth_command, "evaluate": _evaluate_command,
           "reproduce": _reproduce_command}


def command_of(kind: str, r: dict, path: str | None = None) -> tuple[str, bool]:
    """The command that produced report ``r`` (read from ``path``) and whether the report stored it (else
    it is rebuilt from the report, with the output option that writes it at ``path``)."""
    c = r.get("command")
    if isinstance(c, str) and c:
        return c, True
    if isinstance(c, list) and c and all(isinstance(x, str) for x in c):
        return _join(c), True
    return _join(REBUILD[kind](r) + ([] if path is None else _out_args(kind, path))), False


# ------------------------------------------------------------------------------------------ rendering
def _pct(used, total) -> str:
    return f"{100 * used / total:.1f} %" if total else "-"


def _build_tables(r: dict) -> list[str]:
    met = r.get("timing_met")
    if met is None:          # reports written before timing_met: every domain's slack says
        met = all(c.get("slack_ns") is not None and c["slack_ns"] >= 0 for c in r["clocks"].values())
    tools = ", ".join(f"{k} {v}" for k, v in r.get("tools", {}).items())
    L = [f"{r.get('design', '?')} on {r['board']} ({r['device']}), seed {r['seed']}"
         + (", placement only (the placer's estimate)" if r.get("place_only") else "")
         + f"; timing {'met' if met else '**missed**'}; {tools}"
         + (f"; cache key `{r['cache_key']}`" if r.get("cache_key") else "") + ".", "",
         "| clock | target MHz | Fmax MHz | slack ns | critical path (from -> to) | delay ns | logic levels |",
         "|---|---:|---:|---:|---|---:|---:|"]
    for dom, c in r["clocks"].items():
        cp = c.get("critical_path") or {}
        path = f"`{cp['from']}` -> `{cp['to']}`" if cp.get("from") else "-"
        fmax = "-" if c.get("fmax_mhz") is None else f"{c['fmax_mhz']:.2f}"
        slack = "-" if c.get("slack_ns") is None else f"{c['slack_ns']:.3f}"
        L.append(f"| {dom} | {c['target_mhz']:g} | {fmax} | {slack} | {path} | {cp.get('delay_ns', '-')} "
                 f"| {cp.get('logic_levels', '-')} |")
    if not r["clocks"]:
        L.append("| (no clock domain timed) | | | | | | |")
    L += ["", "| resource | used | available | used % |", "|---|---:|---:|---:|"]
    for res, (used, total) in r["utilisation"].items():
        L.append(f"| {res} | {used:,} | {total:,} | {_pct(used, total)} |")
    return L


def _synth_tables(r: dict) -> list[str]:
    fmax = any("fmax_mhz_ecp5" in b for b in r["blocks"])
    cap = r["capacity"]
    L = [f"{r['device']} ({r['family']}): {cap['aluts']:,} ALUTs, {cap['ram_bits']:,} RAM bits, {cap['mult18']} "
         f"18x18 multipliers. Model: {r['model']}.", "",
         "| block | ALUTs | registers | RAM bits | M512 | M4K | M-RAM | 18x18 mult |"
         + (" Fmax ECP5 MHz |" if fmax else ""),
         "|---|---:|---:|---:|---:|---:|---:|---:|" + ("---|" if fmax else "")]
    rows = list(r["blocks"])
    if r.get("total") is not None and len(rows) > 1:
        rows.append(dict(r["total"], block=f"**total** ({r['total']['block']})"))
    for b in rows:
        p = b["pct"]
        line = (f"| {b['block']} | {b['aluts']:,} ({p['aluts']:.1f} %) | {b['registers']:,} ({p['registers']:.1f} %) "
                f"| {b['ram_bits']:,} ({p['ram_bits']:.1f} %) | {b['m512']} | {b['m4k']} | {b['mram']} "
                f"| {b['mult18']:g} ({p['mult18']:.1f} %) |")
        if fmax:
            f = b.get("fmax_mhz_ecp5")
            line += " " + (", ".join(f"{k} {v:.0f}" for k, v in f.items()) if f else "-") + " |"
        L.append(line)
    for name, why in r.get("skipped", {}).items():
        L.append(f"| {name} | not estimated: {why} | | | | | | |" + (" |" if fmax else ""))
    fit = r.get("fit")
    if fit:
        res = list(fit["devices"][0]["resources"]) if fit["devices"] else []
        L += ["", "| device | " + " | ".join(res) + " | fits |", "|---|" + "---:|" * len(res) + "---|"]
        for d in fit["devices"]:
            cells = [f"{d['resources'][k]['used']:,g}/{d['resources'][k]['available']:,}"
                     + ("" if d["resources"][k]["fits"] else " !")
                     + (" (virtual pins)" if d["resources"][k].get("virtual_pins") else "") for k in res]
            L.append(f"| {d['device']} | " + " | ".join(cells) + f" | {'yes' if d['fits'] else 'no'} |")
        L += ["", f"Smallest Stratix II that holds it: {fit.get('smallest') or 'none'} (used/available; ! = over; "
                  "virtual pins: the ports beyond the package's user I/O)."]
    return L


def _evaluate_tables(r: dict) -> list[str]:
    # heavy: kept off `siftrtl --help`: sim.experiments.evaluate (skimage)
    from ..experiments.evaluate import format_groups, format_table

    last = list(next(iter(r["average"].values()))["by_ratio"])[-1]
    return [f"{r['set']} set: {len(r['pairs'])} pairs, golden (= RTL) vs OpenCV SIFT at the same ratios, "
            f"tolerance {r['settings']['tol']:g} px.", "", format_table(r), "",
            f"Per transform, ratio {last}:", "", format_groups(r, last), "",
            f"Per image, ratio {last}:", "", format_groups(r, last, key="per_image")]


def _reproduce_tables(r: dict) -> list[str]:
    # local: looked up at call time, tests stub sim.experiments.tables.markdown
    from ..experiments.tables import markdown

    lines = markdown(r).splitlines()
    # its title gives way to this page's heading; its sections go two levels down
    return [("##" + ln) if ln.startswith("#") else ln for ln in lines[1:]]


TABLES = {"build": _build_tables, "synth": _synth_tables, "evaluate": _evaluate_tables,
          "reproduce": _reproduce_tables}


def render(reports: list[tuple[str, str, dict]], regenerate: str | None = None) -> str:
    """The markdown page of ``reports`` (``(path, kind, report)``, :func:`load_report`'s); ``regenerate``
    is the ``siftrtl results`` command, listed at the top with the commands that made the reports."""
    heads, body = [], []
    for kind in KINDS:
        mine = [(p, r) for p, k, r in reports if k == kind]
        if not mine:
            continue
        body += ["", f"## {TITLES[kind]}"]
        for path, r in mine:
            try:
                cmd, stored = command_of(kind, r, path)
                tables = TABLES[kind](r)
            except (KeyError, IndexError, TypeError, ValueError, AttributeError, StopIteration) as e:
                raise UserError(f"{path}: not a complete siftrtl {kind} report ({type(e).__name__}: {e})") from None
            heads.append(cmd)
            cached = kind == "build" and not _out_args(kind, path)
            body += ["", f"### `{cmd}`", "",
                     f"Report `{_show(path)}`" + ("" if stored else "; the report stores no command line, this one is "
                                           "rebuilt from what it records") + "."
                     + (" It is a build cache entry, named by the design's and tools' hash: the command finds it "
                        "again for the same design (and writes it to its `--out` too); other code gets another."
                        if cached else ""), "", *tables]
    top = ["# Results", "", "Made by `siftrtl results` from the JSON reports below; do not edit it by hand. "
           "To regenerate it, run the commands that made the reports, then the last one:", "", "```sh",
           *dict.fromkeys(heads)] + ([regenerate] if regenerate else []) + ["```"]
    return "\n".join(top + body) + "\n"
