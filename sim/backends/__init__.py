"""One stream-driver API over two cycle simulators: Verilator (fast, full frames) and pysim (Amaranth's).

``simulate(RunSpec(component, inputs, outputs, clocks=...))`` feeds lists of payloads into the
component's input streams, collects every transfer of its output streams, samples named status outputs
("monitors") and returns a :class:`SimResult`. Both backends run the *same* algorithm (written once in C++ in
``sim/backends/harness.cpp`` and once in Python in ``sim/backends/pysim.py``), so for the same design and the
same arguments they give identical outputs and identical cycle counts -- also with random gaps and
stalls, because both draw them from the same splitmix64 generator (a property the project's acceptance
test relies on only for ``gap=stall=0``).

Example::

    from sim.backends import Monitors, RunSpec, Traffic, simulate
    res = simulate(RunSpec(Cross(), {"i": words}, {"o": len(words)},   # or {"o": None}: until quiet
                           clocks={"a": 100e6, "b": 27e6}, port_domains={"i": "a", "o": "b", "w_level": "a"},
                           monitors=Monitors(["w_level"]), traffic=Traffic(gap=0.1, seed=1),
                           backend="verilator"))                       # or "pysim"
    res.outputs["o"], res.cycles, res.monitors["w_level"].max(), res.stop_reason

The options come in groups (:mod:`sim.backends.plan`): :class:`Traffic` (random gaps and stalls),
:class:`Schedule` (timed inputs, pulses, reset), :class:`Stop` (when the run ends), :class:`Monitors`,
:class:`Vcd` (a waveform) and :class:`Build` (the Verilator cache).

Ports are named as in the Verilog: ``"o"``, ``"dog__0"`` for ``dog[0]`` of a port array (``"dog[0]"`` is
accepted too). Input payloads are ints (packed bits), dicts/lists for the layout, or a uint64 numpy
array (``pack_fields`` builds one without a Python loop). Top-level streams need real ``valid`` and
``ready`` signals for the Verilator backend (Amaranth cannot emit ``always_ready`` constant ports).

The algorithm, shared by both backends
--------------------------------------
*Clocks.* Every domain ``d`` in ``clocks`` runs at its frequency ``f``; its edges are placed exactly where
``Simulator.add_clock(1/f)`` would put them, on an integer femtosecond time line: with
``period_fs = int((1/f) * 1e15)``, ``half = period_fs // 2`` and ``phase = int((1/f) / 2 * 1e15)``, the k-th rising
edge (k = 0, 1, ...) is at ``phase + 2*half*k`` fs. The simulation jumps from one event to the nearest next
edge of any clock. Ties (two domains with a rising edge at the same femtosecond) are *simultaneous*:
all their pre-edge values are sampled, all their clocks rise together and the design is evaluated once,
exactly as two ``add_clock`` clocks toggling in the same pysim delta cycle. Only positive-edge domains are
supported. Falling edges carry no logic, so they are merged into the post-edge update unless a VCD is
written, in which case they are separate events at their true times (outputs do not change).

*One rising-edge event* for the set R of domains rising at time t:

1. sample pre-edge values of the streams in R: an input stream whose valid we drive and whose ready is
   high has transferred its payload (advance to the next item); an output stream whose ready we drive and
   whose valid is high has transferred (record the payload and the edge number); monitors of a domain in
   R are recorded when the edge number (1-based) is a multiple of ``Monitors.every``;
2. raise the clocks of R, evaluate; ``cycles[d] += 1``;
3. stop check (below); the monitors' final values are read here if stopping;
4. post-edge update for R: a source that is not holding an unaccepted item presents its next item with
   probability ``1 - gap`` (valid and payload then stay put until the item is accepted, the stream rules of
   Amaranth's ``amaranth.lib.stream``); a sink drives ready with probability ``1 - stall``; during the
   first ``Schedule.reset_cycles`` edges of a domain its reset is high and its sources/sinks are idle; evaluate.

At time 0 (before any edge) every domain gets step 4. A sink with an expected count stops accepting
(ready low) once it has its count; a sink with count ``None`` is done when every input is drained and it
has seen ``Stop.quiet_cycles`` edges of its domain without a transfer. The run stops (``stop_reason="done"``)
when every sink is done (with no sinks: when the inputs are drained), or (``"max_cycles"``) when any
domain reaches ``Stop.max_cycles`` edges.

*Reset.* By default (``Schedule.reset_cycles=0``) no reset is asserted in either backend: Amaranth's ``init``
values are the power-up state in pysim and in the emitted Verilog alike.

*Random gaps/stalls.* Stream i (inputs first, then outputs, in dict order) owns a splitmix64 state seeded
from ``Traffic.seed`` and i; a draw ``r`` idles the source (stalls the sink) when ``r < int(p * 2**64)``.
"""

from __future__ import annotations

import dataclasses
import time

from . import pysim, verilator
from .plan import (  # noqa: F401  (from_words, to_words: re-exported, not in __all__)
    Build,
    Monitors,
    RunSpec,
    Schedule,
    SimResult,
    Stop,
    Traffic,
    Vcd,
    from_words,
    make_plan,
    pack,
    pack_fields,
    to_words,
    unpack,
    unpack_fields,
)
from .vcd import check_vcd_path, parse_vcd_cycles, vcd_limit, window_fs

__all__ = ["simulate", "RunSpec", "Traffic", "Schedule", "Stop", "Monitors", "Vcd", "Build", "SimResult",
           "bench", "pack", "unpack", "pack_fields", "unpack_fields", "BACKENDS"]

BACKENDS = ("verilator", "pysim")


# ---------------------------------------------------------------------------------------------------
# the entry points


def simulate(spec: RunSpec) -> SimResult:
    """Cycle-simulate ``spec.component`` (a ``wiring.Component``) with the stream stimulus of ``spec``
    (a :class:`RunSpec`); see the module docstring for the exact cycle semantics."""
    plan = make_plan(spec)
    if spec.backend not in BACKENDS:
        raise ValueError(f"backend {spec.backend!r} not in {BACKENDS}")
    vcd = None if spec.vcd is None else spec.vcd.path
    window, limit = _vcd_window(spec.vcd, plan)
    if spec.backend == "verilator":
        res = verilator.run_plan(plan, vcd=vcd, cache_dir=spec.build.cache_dir, build_jobs=spec.build.jobs,
                                 vcd_window=window, vcd_limit=limit)
    else:
        res = pysim.run_plan(plan, vcd=vcd, vcd_window=window, vcd_limit=limit)
    res.shapes = {s.name: s.shape for s in plan.outputs}
    return res


def _vcd_window(vcd: Vcd | None, plan) -> tuple:
    """``(window_fs or None, byte limit)`` of a waveform request (its path checked first), or (None, None)."""
    if vcd is None:
        return None, None
    check_vcd_path(vcd.path)
    cycles = parse_vcd_cycles(vcd.cycles if vcd.cycles is not None else getattr(vcd.path, "cycles", None))
    return (None if cycles is None else window_fs(plan, cycles)), vcd_limit(vcd.limit)


def bench(spec: RunSpec, *, backends=BACKENDS, pysim_max_cycles: int | None = None, print_fn=print) -> dict:
    """Run ``spec`` once on each backend and print simulated cycles per second and the Verilator/pysim ratio.

    ``pysim_max_cycles`` caps the pysim run (pysim is ~1000x slower); rates are per simulated edge
    summed over all domains, per CPU second of the simulation loop only (not the build, not the file I/O;
    CPU rather than wall time so that other jobs on the machine do not distort the ratio).
    Returns ``{backend: cycles_per_s, ..., "ratio": verilator/pysim}``.
    """
    rates = {}
    for be in backends:
        run = dataclasses.replace(spec, backend=be)
        if be == "pysim" and pysim_max_cycles is not None:
            run = dataclasses.replace(run, stop=dataclasses.replace(spec.stop, max_cycles=pysim_max_cycles))
        t0 = time.perf_counter()
        res = simulate(run)
        total = time.perf_counter() - t0
        rates[be] = res.cycles_per_s(cpu=True)
        extra = "" if res.build_s is None else f", build {res.build_s:.1f} s{' (cached)' if res.build_cached else ''}"
        print_fn(f"{be:9s}: {sum(res.cycles.values()):>10d} cycles {dict(res.cycles)} in {res.cpu_s:.3f} CPU s "
                 f"({res.sim_s:.3f} s wall) = {rates[be]:,.0f} cycles/CPU-s (total {total:.1f} s{extra}; "
                 f"stop: {res.stop_reason})")
    if "verilator" in rates and "pysim" in rates and rates["pysim"] > 0:
        rates["ratio"] = rates["verilator"] / rates["pysim"]
        print_fn(f"ratio verilator/pysim: {rates['ratio']:,.0f}x")
    return rates
