"""Helpers to drive Amaranth streams under Amaranth's simulator (pysim): the one test shape.

``frame_payloads`` turns an image into the list of pixel-stream payloads; ``run_streams`` feeds
lists of payloads into input streams (optionally with random gaps, as a camera's blanking gives) and
collects every transfer of the output streams, with random back-pressure if asked.
"""

from __future__ import annotations

import random

import numpy as np
from amaranth.sim import Simulator

__all__ = ["frame_payloads", "payloads_to_image", "run_streams"]


def frame_payloads(img: np.ndarray) -> list[dict]:
    """Raster-order pixel payloads (``data``, ``first``, ``eol``, ``last``) of one 2-D frame."""
    h, w = img.shape
    out = []
    for y in range(h):
        for x in range(w):
            out.append({"data": int(img[y, x]), "first": int(x == 0 and y == 0), "eol": int(x == w - 1),
                        "last": int(x == w - 1 and y == h - 1)})
    return out


def payloads_to_image(payloads, w: int, h: int, field: str = "data", signed_bits: int | None = None):
    """Rebuild an (h, w) int array from collected payload dicts, checking the marker bits."""
    if len(payloads) != w * h:
        raise AssertionError(f"expected {w * h} pixels, got {len(payloads)}")
    vals = np.array([p[field] for p in payloads], dtype=np.int64).reshape(h, w)
    if signed_bits:
        vals = np.where(vals >= 1 << (signed_bits - 1), vals - (1 << signed_bits), vals)
    for i, p in enumerate(payloads):
        x, y = i % w, i // w
        exp = (int(x == 0 and y == 0), int(x == w - 1), int(x == w - 1 and y == h - 1))
        got = (p.get("first", exp[0]), p.get("eol", exp[1]), p.get("last", exp[2]))
        if tuple(int(v) for v in got) != exp:
            raise AssertionError(f"marker bits wrong at pixel ({x}, {y}): {got} != {exp}")
    return vals


def _as_dict(value, layout_fields):
    if layout_fields is None:
        return int(value)
    return {k: int(value[k]) if not hasattr(value[k], "shape") else value[k] for k in layout_fields}


def run_streams(dut, inputs: dict, outputs: dict, *, domain: str = "sync", period: float = 1e-8,
                gap: float = 0.0, stall: float = 0.0, seed: int = 0, max_cycles: int = 10_000_000,
                extra_clocks: dict | None = None, vcd: str | None = None, on_cycle=None):
    """Simulate ``dut`` until every output stream has delivered its expected count.

    ``inputs``: ``{stream_interface: [payload, ...]}``; ``outputs``: ``{name: (stream_interface, count)}``.
    ``gap`` / ``stall``: probability that a source idles / a sink refuses in a given cycle.
    Returns ``({name: [payload dict or int, ...]}, cycles)``.
    """
    rng = random.Random(seed)
    sim = Simulator(dut)
    sim.add_clock(period, domain=domain)
    for dom, per in (extra_clocks or {}).items():
        sim.add_clock(per, domain=dom)
    got = {name: [] for name in outputs}
    state = {"cycles": 0, "done": False}

    def fields_of(port):
        layout = getattr(port.payload, "shape", lambda: None)()
        return list(layout.members.keys()) if hasattr(layout, "members") else None

    def make_source(port, items):
        async def source(ctx):
            for item in items:
                while gap and rng.random() < gap:
                    ctx.set(port.valid, 0)
                    await ctx.tick(domain)
                ctx.set(port.payload, item)
                ctx.set(port.valid, 1)
                await ctx.tick(domain).until(port.ready)
            ctx.set(port.valid, 0)
        return source

    def make_sink(name, port, count):
        names = fields_of(port)

        async def sink(ctx):
            while len(got[name]) < count:
                ready = 0 if (stall and rng.random() < stall) else 1
                ctx.set(port.ready, ready)
                _, _, valid, payload = await ctx.tick(domain).sample(port.valid, port.payload)
                if valid and ready:
                    got[name].append(_as_dict(payload, names))
            ctx.set(port.ready, 0)
        return sink

    async def watchdog(ctx):
        while not all(len(got[n]) >= c for n, (_, c) in outputs.items()):
            await ctx.tick(domain)
            state["cycles"] += 1
            if on_cycle is not None:
                on_cycle(ctx)
            if state["cycles"] > max_cycles:
                raise TimeoutError(f"outputs incomplete after {max_cycles} cycles: "
                                   + ", ".join(f"{n} {len(got[n])}/{c}" for n, (_, c) in outputs.items()))

    for port, items in inputs.items():
        sim.add_testbench(make_source(port, items), background=True)
    for name, (port, count) in outputs.items():
        sim.add_testbench(make_sink(name, port, count), background=True)
    sim.add_testbench(watchdog)
    if vcd:
        with sim.write_vcd(vcd):
            sim.run()
    else:
        sim.run()
    return got, state["cycles"]
