"""Running a SPACE on Dask (:mod:`sim.experiments.explore`): the cluster (``--cluster``), the tasks and
their results, ``DIR/results.jsonl`` (read, appended to, rewritten sorted), the progress bar and its
view of the workers' Verilator builds."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import pathlib
import re
import threading
import time
import warnings

from ...io import UserError, atomic_output, check_writable, write_json
from .keys import canonical_json, plan
from .pareto import write_front
from .space import Space
from .tasks import BUILD_TOPIC, _assemble, accuracy_task, area_task, cycles_task, design_task

__all__ = ["RETRIES", "explore", "parse_cluster", "read_results"]

RETRIES = 2


# ------------------------------------------------------------------------------------------ progress
class _BuildStatus:
    """The client's view of the workers' Verilator builds: the bar's postfix says which stage the
    longest one is in and for how long (a full design takes minutes), refreshed every second."""

    def __init__(self, client, bar):
        self.client, self.bar, self.builds = client, bar, {}
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._tick, daemon=True, name="siftrtl-explore-builds")

    def _event(self, event):
        _, ev = event
        with self.lock:
            k = (ev.get("worker"), ev.get("what"))
            if ev.get("done"):
                self.builds.pop(k, None)
            else:
                self.builds[k] = (ev.get("stage"), time.monotonic() - float(ev.get("elapsed", 0.0)))

    def text(self) -> str:
        with self.lock:
            if not self.builds:
                return ""
            (w, what), (stage, t0) = min(self.builds.items(), key=lambda kv: kv[1][1])
            more = len(self.builds) - 1
        return (f"verilator: building {what} ({stage}) {time.monotonic() - t0:.0f} s"
                + (f", {more} more build(s)" if more else ""))

    def _tick(self):
        shown = ""
        while not self.stop.wait(1.0):
            t = self.text()
            if t or shown:
                self.bar.set_postfix_str(t)
                shown = t

    def __enter__(self):
        try:
            self.client.subscribe_topic(BUILD_TOPIC, self._event)
        except Exception:            # noqa: BLE001 - only informative
            return self
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join()
        with contextlib.suppress(Exception):
            self.client.unsubscribe_topic(BUILD_TOPIC)
        return False


# ------------------------------------------------------------------------------------------ Dask
def parse_cluster(spec) -> tuple[str, object]:
    """``("local", n_workers)`` or ``("address", "tcp://host:port")`` from ``--cluster``."""
    if spec is None or spec == "local":
        try:
            n = len(os.sched_getaffinity(0))
        except AttributeError:
            n = os.cpu_count() or 1
        return "local", max(1, n)
    if isinstance(spec, str) and spec.startswith("local:"):
        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise UserError(f"--cluster {spec}: local:N needs N >= 1 workers")
        return "local", n
    if isinstance(spec, str) and re.fullmatch(r"(tcp|tls)://[^\s/:]+:\d+", spec):
        return "address", spec
    raise UserError(f"--cluster {spec!r}: give local, local:N or a scheduler address tcp://HOST:PORT")


@contextlib.contextmanager
def _client(spec):
    try:
        from distributed import Client, LocalCluster  # heavy: only for explore's cluster (~0.4 s)
    except ImportError:
        raise UserError("explore needs dask.distributed (pip install distributed)") from None
    kind, arg = parse_cluster(spec)
    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker",
                 "distributed.core", "distributed.comm", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if kind == "local":
            cluster = LocalCluster(n_workers=arg, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.CRITICAL, memory_limit=0)
            client = Client(cluster)
        else:
            cluster = None
            try:
                client = Client(arg, timeout="20s")
            except (OSError, TimeoutError) as e:
                raise UserError(f"--cluster {arg}: cannot reach the Dask scheduler ({e})") from None
    try:
        yield client
    finally:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            client.close()
            if cluster is not None:
                cluster.close()


def _workers(client) -> int:
    try:
        return len(client.scheduler_info()["workers"])
    except Exception:            # noqa: BLE001 - only informative
        return 0


def read_results(path: pathlib.Path) -> tuple[dict, bool]:
    """``({key: line text}, clean)`` of an existing results.jsonl; a last line cut off by an interrupted
    run is dropped (``clean`` False); any other bad line is a user error."""
    if not path.exists():
        return {}, True
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    lines = text.split("\n")
    clean = True
    if lines and lines[-1] == "":
        lines.pop()
    elif lines:
        lines.pop()                       # no newline at the end: an interrupted write
        clean = False
    out = {}
    for i, ln in enumerate(lines):
        try:
            obj = json.loads(ln)
        except ValueError:
            if i == len(lines) - 1:
                clean = False
                continue
            obj = None
        bad = _results_line_problem(obj)
        if bad:
            raise UserError(f"{path}: line {i + 1} is not a results line ({bad}); move the file away to start "
                            f"afresh") from None
        out[obj["key"]] = ln
    return out, clean


#: The sections of a results line the loader and the front read, and the keys each must have
#: (numbers; ``accuracy`` maps ratios to these).
_RESULT_SECTIONS = {"accuracy": (), "area": ("aluts", "ram_bits"), "cycles": (), "throughput": ()}


def _results_line_problem(obj) -> str | None:
    """What is wrong with one parsed results.jsonl line (None: usable)."""
    if not isinstance(obj, dict):
        return "not a JSON object"
    key = obj.get("key")
    if not (isinstance(key, str) and re.fullmatch(r"[0-9a-f]{64}", key)):
        return f"'key' must be a sha256 hex string, got {key!r}"[:200]
    if not isinstance(obj.get("label", ""), str):
        return "'label' must be a string"
    for name, numbers in _RESULT_SECTIONS.items():
        if name not in obj:
            continue
        sec = obj[name]
        if not isinstance(sec, dict):
            return f"'{name}' must be an object"
        for k in numbers:
            if isinstance(sec.get(k), bool) or not isinstance(sec.get(k), (int, float)):
                return f"'{name}.{k}' must be a number"
        if name == "accuracy" and not all(isinstance(v, dict) for v in sec.values()):
            return "'accuracy' must map ratios to objects"
    return None


def _write_lines(path: pathlib.Path, lines) -> None:
    with atomic_output(str(path)) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            for ln in lines:
                f.write(ln + "\n")


def explore(space: Space, out, cluster=None, progress: bool = True) -> dict:
    """Measure every point of ``space`` not yet in ``out/results.jsonl`` on a Dask cluster (``cluster``:
    see :func:`parse_cluster`); write the results, the Pareto front (``pareto.png``, ``pareto.md``) and
    the timings. Returns ``{"rows": [line per point, SPACE order], "measured", "skipped", "tasks",
    "failed": {label: error}, "wall_s", "workers"}``. Nothing is written before the SPACE, its inputs,
    the output directory and (when there is something to measure) the cluster are known to be good."""
    # heavy: kept off `siftrtl --help` (which imports this module): ~20 ms
    from tqdm import tqdm

    planned = plan(space)
    parse_cluster(cluster)
    out = pathlib.Path(out)
    results_path = out / "results.jsonl"
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: not a directory")
    existing, clean = read_results(results_path)
    todo = [pl for pl in planned if pl.key not in existing]
    t0 = time.perf_counter()
    failed, n_tasks, workers = {}, 0, 0
    timings = []
    with contextlib.ExitStack() as stack:
        client = stack.enter_context(_client(cluster)) if todo else None
        # --- everything validated (and the cluster up): from here on DIR is written ---
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UserError(f"--out {out}: cannot create directory ({e.strerror or e})") from None
        check_writable(str(results_path))
        if not clean:
            _write_lines(results_path, existing.values())
        if todo:
            bar = tqdm(total=len(planned), initial=len(planned) - len(todo), desc=f"explore {space.name}",
                       unit="point", disable=not progress, dynamic_ncols=True)
            with open(results_path, "a", encoding="utf-8") as fout:
                workers = _workers(client)
                try:
                    with _BuildStatus(client, bar):
                        n_tasks, failed = _run(client, todo, existing, fout, bar, timings)
                finally:
                    bar.close()
    wall = time.perf_counter() - t0
    # canonical final file: every line (this SPACE's and any other's already there), sorted by key
    lines, _ = read_results(results_path)
    text = "".join(lines[k] + "\n" for k in sorted(lines))
    if not results_path.exists() or results_path.read_text(encoding="utf-8") != text:
        _write_lines(results_path, [lines[k] for k in sorted(lines)])
    if timings:
        with open(out / "timings.jsonl", "a", encoding="utf-8") as f:
            for t in sorted(timings, key=lambda t: t["task"]):
                f.write(json.dumps(t, sort_keys=True) + "\n")
    rows = []
    for pl in planned:
        if pl.key in lines:
            r = json.loads(lines[pl.key])
            r["label"], r["mark"] = pl.point.label, pl.point.mark       # this SPACE's names for them
            rows.append(r)
    measured = len(todo) - len(failed)
    summary = {"space": space.name, "points": len(planned), "measured": measured,
               "skipped": len(planned) - len(todo), "failed": failed, "tasks": n_tasks, "wall_s": round(wall, 2),
               "workers": workers, "cluster": cluster or "local",
               "points_per_minute": round(60 * measured / wall, 3) if measured and wall > 0 else None}
    write_json(str(out / "run.json"), summary)
    outputs = write_front(out, space, rows)
    return {**summary, "rows": rows, "outputs": outputs}


def _run(client, todo, existing, fout, bar, timings) -> tuple[int, dict]:
    from distributed import as_completed  # heavy: only for explore's cluster

    futures, waiting, results, failed = {}, {}, {}, {}
    pending = {pl.key: set() for pl in todo}
    by_key = {pl.key: pl for pl in todo}
    ac = as_completed()

    errors = {}

    # Earlier points first, and a point's area estimate (submitted once its design hash is known) before
    # the next points' tasks, so that points finish, and are written, one after another.
    prio = {pl.key: 2 * (len(todo) - i) for i, pl in enumerate(todo)}

    def submit(k, fn, args, pkey, bonus=0, **kw):
        if k in results:                       # a shared task (an area estimate) that already finished
            return futures[k]
        if k in errors:
            fail(k, errors[k])
            return futures[k]
        pending[pkey].add(k)
        waiting.setdefault(k, set()).add(pkey)
        if k not in futures:
            futures[k] = client.submit(fn, *args, key=k, pure=False, retries=RETRIES, priority=prio[pkey] + bonus,
                                       **kw)
            ac.add(futures[k])
        return futures[k]

    for pl in todo:
        for k, args in pl.acc_tasks:
            submit(k, accuracy_task, args, pl.key)
        first = None
        for k, args in pl.cyc_tasks:
            f = submit(k, cycles_task, args, pl.key, **({"after": first} if first is not None else {}))
            first = first if first is not None else f
        if pl.design_task:
            submit(pl.design_task[0], design_task, pl.design_task[1], pl.key)

    def fail(k, err):
        errors[k] = err
        for pkey in waiting.get(k, ()):
            if pkey not in failed and pkey in pending:
                failed[pkey] = err
                pending.pop(pkey)
                bar.update(1)

    for f in ac:
        k = f.key
        if f.status != "finished":
            try:
                exc = f.exception()
                msg = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
            except Exception as e:              # noqa: BLE001 - cancelled / lost
                msg = f"{type(e).__name__}"
            fail(k, f"task {k}: {msg}")
            continue
        res, tim = f.result()
        results[k] = res
        timings.append({"task": k, **{a: (round(b, 3) if isinstance(b, float) else b) for a, b in tim.items()}})
        if k.startswith("design-"):
            ak = "area-" + res[:40]
            results[k] = ak
            for pkey in list(waiting.get(k, ())):
                if pkey in pending:
                    pl = by_key[pkey]
                    submit(ak, area_task, (pl.point.cfg, pl.design_task[1][1], res, pl.design_task[1][2]), pkey,
                           bonus=1)
        for pkey in list(waiting.get(k, ())):
            if pkey not in pending:
                continue
            pending[pkey].discard(k)
            if not pending[pkey]:
                pending.pop(pkey)
                line = canonical_json(_assemble(by_key[pkey], results))
                fout.write(line + "\n")
                fout.flush()
                existing[pkey] = line
                bar.update(1)
    labels = {by_key[k].point.label: v for k, v in failed.items()}
    return len(futures), labels
