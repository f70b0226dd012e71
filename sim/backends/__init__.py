"""One stream-driver API over two cycle simulators: Verilator (fast, full frames) and pysim (Amaranth's).

``simulate(component, inputs, outputs, clocks=...)`` feeds lists of payloads into the component's input
streams, collects every transfer of its output streams, samples named status outputs ("monitors") and
returns a :class:`SimResult`. Both backends run the *same* algorithm (written once in C++ in
``sim/backends/harness.cpp`` and once in Python in ``sim/backends/pysim.py``), so for the same design and the
same arguments they give identical outputs and identical cycle counts -- also with random gaps and
stalls, because both draw them from the same splitmix64 generator (a property the project's acceptance
test relies on only for ``gap=stall=0``).

Example::

    from sim.backends import simulate, pack_fields
    res = simulate(Cross(), {"i": words}, {"o": len(words)},          # or {"o": None}: until quiet
                   clocks={"a": 100e6, "b": 27e6}, port_domains={"i": "a", "o": "b", "w_level": "a"},
                   monitors=["w_level"], backend="verilator")          # or "pysim"
    res.outputs["o"], res.cycles, res.monitors["w_level"].max(), res.stop_reason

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
   R are recorded when the edge number (1-based) is a multiple of ``monitor_every``;
2. raise the clocks of R, evaluate; ``cycles[d] += 1``;
3. stop check (below); the monitors' final values are read here if stopping;
4. post-edge update for R: a source that is not holding an unaccepted item presents its next item with
   probability ``1 - gap`` (valid and payload then stay put until the item is accepted, the stream rules of
   Amaranth's ``docs/stdlib/stream.rst``); a sink drives ready with probability ``1 - stall``; during the
   first ``reset_cycles`` edges of a domain its reset is high and its sources/sinks are idle; evaluate.

At time 0 (before any edge) every domain gets step 4. A sink with an expected count stops accepting
(ready low) once it has its count; a sink with count ``None`` is done when every input is drained and it
has seen ``quiet_cycles`` edges of its domain without a transfer. The run stops (``stop_reason="done"``)
when every sink is done (with no sinks: when the inputs are drained), or (``"max_cycles"``) when any
domain reaches ``max_cycles`` edges.

*Reset.* By default (``reset_cycles=0``) no reset is asserted in either backend: Amaranth's ``init``
values are the power-up state in pysim and in the emitted Verilog alike.

*Random gaps/stalls.* Stream i (inputs first, then outputs, in dict order) owns a splitmix64 state seeded
from ``seed`` and i; a draw ``r`` idles the source (stalls the sink) when ``r < int(p * 2**64)``.
"""

from __future__ import annotations

import time

from .plan import (SimResult, from_words, make_plan, pack, pack_fields, to_words, unpack,  # noqa: F401
                   unpack_fields)

__all__ = ["simulate", "SimResult", "bench", "pack", "unpack", "pack_fields", "unpack_fields", "BACKENDS"]

BACKENDS = ("verilator", "pysim")


# ---------------------------------------------------------------------------------------------------
# the entry points


def simulate(component, inputs: dict, outputs: dict, *, clocks: dict, backend: str = "verilator",
             port_domains: dict | None = None, gap: float = 0.0, stall: float = 0.0, seed: int = 0,
             max_cycles: int = 10_000_000, quiet_cycles: int = 100, reset_cycles: int = 0, busy=None,
             vcd: str | None = None, monitors=None, monitor_every: int = 1, timed=None, pulses=None,
             cache_dir: str | None = None, build_jobs: int | None = None, vcd_cycles=None,
             vcd_limit: int | None = None) -> SimResult:
    """Cycle-simulate ``component`` (a ``wiring.Component``) with stream stimulus.

    ``inputs``: ``{port: [payload, ...]}``, payloads as ints (packed bits) or dicts for the layout;
    ``outputs``: ``{port: expected count or None}``; ports named as in the Verilog (``"o"``, ``"dog__0"``;
    ``"dog[0]"`` also works). ``clocks``: ``{domain: Hz}`` for every domain the design uses;
    ``port_domains``: ``{port or monitor: domain}`` (default: ``"sync"`` if clocked, else the first
    domain). ``monitors``: names of non-stream output ports to sample every ``monitor_every`` edges of
    their domain. ``gap``/``stall``: per-cycle probability that a source idles / a sink refuses.
    ``vcd``: write a waveform there (checked before anything runs; written under a temporary name);
    ``vcd_cycles``: only the cycles ``N`` (the first N) or ``(start, end)`` of the fastest clock
    (default: ``vcd.cycles`` of a :class:`sim.backends.vcd.VcdPath`, else all of them, refused when
    expected to pass ``vcd_limit`` bytes, default 1 GB or ``$SIFTRTL_VCD_LIMIT``). ``busy``: a 1-bit output port; a sink with count ``None`` only
    counts quiet edges while it reads 0 (so "until quiet" can mean "until the design is idle"); a list
    of such ports (each in its own domain) counts while all read 0. ``timed``: ``{input port: edge
    numbers}`` makes that input a camera: item k is presented (valid high) for exactly the one cycle
    that ends with rising edge ``times[k]`` (1-based) of its domain, whether or not it is taken
    (``SimResult.refused`` counts the items that met a low ready). ``pulses``: ``{input port: (domain,
    first, end)}`` drives a 1-bit input high from edge ``first`` to edge ``end`` of ``domain`` (e.g. an
    asynchronous reset in mid-run).
    See the module docstring for the exact cycle semantics.
    """
    plan = make_plan(component, inputs, outputs, clocks=clocks, port_domains=port_domains,
                     monitors=monitors, gap=gap, stall=stall, seed=seed, max_cycles=max_cycles,
                     quiet_cycles=quiet_cycles, reset_cycles=reset_cycles, monitor_every=monitor_every,
                     busy=busy, timed=timed, pulses=pulses)
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} not in {BACKENDS}")
    window, limit = None, None
    if vcd is not None:
        from .vcd import check_vcd_path, parse_vcd_cycles, vcd_limit as default_limit, window_fs
        check_vcd_path(vcd)
        cycles = parse_vcd_cycles(vcd_cycles if vcd_cycles is not None else getattr(vcd, "cycles", None))
        window = None if cycles is None else window_fs(plan, cycles)
        limit = default_limit(vcd_limit)
    if backend == "verilator":
        from . import verilator
        res = verilator.run_plan(plan, vcd=vcd, cache_dir=cache_dir, build_jobs=build_jobs, vcd_window=window,
                                 vcd_limit=limit)
    else:
        from . import pysim
        res = pysim.run_plan(plan, vcd=vcd, vcd_window=window, vcd_limit=limit)
    res.shapes = {s.name: s.shape for s in plan.outputs}
    return res


def bench(component, inputs, outputs, clocks, *, backends=BACKENDS, pysim_max_cycles: int | None = None,
          print_fn=print, **kwargs) -> dict:
    """Run each backend once and print simulated cycles per second and the Verilator/pysim ratio.

    ``pysim_max_cycles`` caps the pysim run (pysim is ~1000x slower); rates are per simulated edge
    summed over all domains, per CPU second of the simulation loop only (not the build, not the file I/O;
    CPU rather than wall time so that other jobs on the machine do not distort the ratio).
    Returns ``{backend: cycles_per_s, ..., "ratio": verilator/pysim}``.
    """
    rates = {}
    for be in backends:
        kw = dict(kwargs)
        if be == "pysim" and pysim_max_cycles is not None:
            kw["max_cycles"] = pysim_max_cycles
        t0 = time.perf_counter()
        res = simulate(component, inputs, outputs, clocks=clocks, backend=be, **kw)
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
