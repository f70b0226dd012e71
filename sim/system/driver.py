# amaranth: UnusedElaboratable=no
# (the top level is built here and handed to the simulators, which may use a cached Verilog of it)
"""Whole-system cycle simulation: frames through :class:`hdl.top.SiftTop` from a camera, compared with golden.

``run_frames(frames, cfg, backend=...)`` streams every frame into the camera port at the sensor's times
(:mod:`sim.system.camera`: one pixel per pixel clock during active video, nothing during blanking, never
waiting), all in one simulation so that state leaking from one frame to the next would show; it
collects OriMag's streams and the feature stream, samples the camera, FIFO and Kp monitors, and returns
a :class:`SystemRun`: per frame the RTL features (FEATURE_DTYPE, sorted like golden), the OriMag images,
the camera pixels lost, FIFO maxima and drops, and the cycles of each clock domain.

A frame the design could not take whole (a camera overrun cuts it, :mod:`hdl.camera`; a full DoG->Kp
FIFO drops its rest, :mod:`hdl.kp.fifo`) is still exactly specified: the DoG block passes on a prefix
of every image (:func:`golden.dog.cut_frame`), OriMag a prefix of its results
(:func:`golden.orimag.cut_pixels`) and Kp the features of the centres whose words arrived
(``golden.kp.detect(..., words=)``). :func:`golden_frames` builds that expectation from what the run
measured, and :func:`compare` checks it with ``np.array_equal``: an intact frame must equal golden's, a
damaged one golden's for the part that arrived.
"""

from __future__ import annotations

import copy
import dataclasses
from collections import Counter

import numpy as np
from amaranth.lib import data

from golden import pipeline as golden_pipeline  # golden_pipeline.run looked up per call (tests replace it)
from golden.config import SiftConfig
from golden.descriptor_int import descriptor_records, orientations
from golden.dog import cut_frame
from golden.features import DESCRIPTOR_DTYPE, FEATURE_DTYPE, sort_descriptors
from golden.kp import detect
from golden.orimag import cut_pixels
from hdl.clocking import ClockedTop
from hdl.layouts import TOTAL_BITS, descriptor_layout, feature_layout
from hdl.status import status_port, status_ports
from hdl.top import DOMAINS, SiftTop, port_domains

from ..backends import Monitors, RunSpec, Schedule, Stop, Vcd, simulate
from ..backends.plan import field_columns
from ..frames import frame_packed
from .camera import START_EDGE, camera_times

__all__ = ["SystemRun", "stimulus", "run_frames", "compare", "golden_frames", "frame_report", "FEATURE_FIELDS",
           "intact", "delivered_whole", "frame_losses", "saturated", "undescribed", "run_losses", "instance_ranks"]

FEATURE_FIELDS = ("octave", "scale", "x", "y", "off_x", "off_y", "off_s", "contrast", "moves")
_SIGNED_FIELDS = ("off_x", "off_y", "off_s", "contrast")
#: Edges of its domain that every sink waits with nothing to do, after the camera finished and no domain
#: is busy, before the run ends (covers the Kp-counter snapshot's round trip into the pixel domain).
QUIET_CYCLES = 256


@dataclasses.dataclass
class SystemRun:
    cfg: SiftConfig
    backend: str
    n_frames: int
    features: list            # per frame: FEATURE_DTYPE array sorted by (octave, y, x, scale)
    orimag: list              # per frame: per octave (mag, bin) int32 images (zero beyond orimag_count)
    orimag_count: list        # per frame: per octave, OriMag results received (w*h when intact)
    camera_lost: list         # per frame: camera pixels lost (refused or discarded after a refusal)
    camera_overrun: bool      # sticky flag at the end of the run
    camera_lost_total: int    # the camera's own count since reset (saturating at 2**TOTAL_BITS - 1)
    kp_words: list            # per frame: per octave, DoG words that reached Kp
    fifo_max: list            # per frame: [max occupancy per octave]
    fifo_drop: list           # per frame: [words dropped per octave]
    fifo_max_total: list      # [per octave] since reset
    fifo_overflow: list       # [per octave] sticky flag at the end
    fifo_dropped: list        # [per octave] words dropped in the whole run (the FIFO's count since reset)
    fifo_trace: dict          # {"t_s": times, "level": (octaves, n) array} sampled levels
    cycles: dict              # {domain: rising edges simulated}
    kp_status: dict           # Kp cycle accounting at the end of the run (summed over the cores)
    wall_s: float
    sim_s: float
    build_s: float | None
    stop_reason: str
    frame_cycles: float = 0.0  # pixel-domain cycles per frame, measured between frames' last pixels
    #: with ``descriptors=True``: per frame the engine's DESCRIPTOR_DTYPE records (sort_descriptors order)
    descriptors: list | None = None
    desc_status: dict | None = None   # the engine's monitors at the end of the run
    desc_cycles: dict | None = None   # orimag-domain cycles per descriptor (min / mean / max), measured
    params: object = None              # the descriptor parameters of the engine
    #: with ``descriptors=True``: per frame, the features Kp emitted that did not get every descriptor
    #: (dropped by the engine: queue full, or late, possibly after their first orientation's descriptor)
    desc_lost: list | None = None
    #: frames lost whole to a reset (``reset=``): the counters start after them
    first_frame: int = 0

    @property
    def fps_measured(self) -> float | None:
        """Frames per second the design took, measured between successive frames' last pixels at the
        configured pixel clock; None with fewer than two frames (nothing to measure)."""
        return self.cfg.clocks["pixel"] / self.frame_cycles if self.frame_cycles else None

    @property
    def fps(self) -> float | None:
        """:attr:`fps_measured` (the JSON's ``fps``)."""
        return self.fps_measured

    @property
    def fps_sensor(self) -> float:
        """The frame rate the sensor timing and pixel clock give (the configured rate)."""
        return self.cfg.frame_rate

    @property
    def camera_overruns(self) -> list:
        """Per frame: camera pixels lost (the JSON key ``camera_overruns``)."""
        return self.camera_lost

    @property
    def cycles_per_s(self) -> float:
        return sum(self.cycles.values()) / self.sim_s if self.sim_s else float("inf")


def _field(v: int, f) -> int:
    """The bits of layout field ``f`` (a ``data.Field``) in the packed payload ``v``, unsigned."""
    return (v >> f.offset) & ((1 << f.width) - 1)


def _signed(v: np.ndarray, bits: int) -> np.ndarray:
    v = np.asarray(v, dtype=np.int64)
    return np.where(v >= 1 << (bits - 1), v - (1 << bits), v)


def stimulus(frames, cfg: SiftConfig, start: int = START_EDGE):
    """``(camera words, edge times)`` for :func:`sim.backends.simulate` of :class:`hdl.top.SiftTop`: the
    frames' pixels packed in raster order and the pixel-clock edge at which the camera shows each."""
    words = np.concatenate([frame_packed(np.asarray(f, dtype=np.uint8)) for f in frames])
    return words, camera_times(cfg, len(frames), start)


def _last_per_index(index, values, n, final=None):
    """For each k < n: the last sample of ``values`` taken while ``index == k``, else 0."""
    out = [0] * n
    for k in range(n):
        sel = np.flatnonzero(index == k)
        if len(sel):
            out[k] = int(values[sel[-1]])
    return out


def run_frames(frames, cfg: SiftConfig, *, backend: str = "verilator", vcd: str | None = None,
               monitor_every: int | None = None, max_cycles: int | None = None, reset=None,
               times=None, descriptors: bool = False, params=None) -> SystemRun:
    """Simulate ``frames`` (list of (H, W) uint8) from the camera; see the module docstring.

    ``reset``: ``(first, end)`` pixel-clock edges during which the top level's asynchronous reset is held
    (through :class:`hdl.clocking.ClockedTop`'s reset synchronisers); everything the design produced
    before it ends is then dropped from the results (the frames it spans are reported as lost).
    ``times``: the camera's pixel times instead of the sensor timing's (:func:`sim.system.camera.camera_times`),
    e.g. a frame streamed without blanking to force overruns. ``descriptors``: with the on-chip descriptor
    engine (``params``: its DescriptorParams), whose records come back in ``SystemRun.descriptors``."""
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    top, dut = _build_design(cfg, descriptors, params, reset)
    words, times = _stimulus(frames, cfg, times)
    every = monitor_every or 4
    res = _run(dut, cfg, len(frames), words, times, backend=backend, vcd=vcd, every=every,
               max_cycles=max_cycles, reset=reset, descriptors=descriptors)
    win = _window(res, cfg, len(frames), times, every, reset)
    camera, frames_in = _decode_camera(res, cfg, win)
    cuts = _cuts(cfg, camera["camera_lost"])
    fifo = _decode_fifo(res, cfg, win, cuts, frames_in)
    kp_frames = _kp_frames(cfg, win, cuts, fifo["kp_words"])
    orimag = _decode_orimag(res, cfg, win, cuts)
    features = _decode_features(res, cfg, win, kp_frames)
    desc = _decode_descriptors(res, top, cfg, win, kp_frames, orimag["orimag"], features["features"]) \
        if descriptors else {}
    return SystemRun(cfg=cfg, backend=backend, n_frames=win.n, first_frame=win.first_frame,
                     kp_status=_decode_kp_stats(res, cfg), **camera, **fifo, **orimag, **features, **desc,
                     cycles=dict(res.cycles), wall_s=res.wall_s, sim_s=res.sim_s, build_s=res.build_s,
                     stop_reason=res.stop_reason)


# ---------------------------------------------------------------------------------------------------
# run_frames, step by step: build, stimulus, run, then decode the streams and the four monitors


def _build_design(cfg: SiftConfig, descriptors: bool, params, reset):
    """``(top, dut)``: the :class:`hdl.top.SiftTop` and the component simulated, which is the top itself or,
    for a run with a reset, the top in :class:`hdl.clocking.ClockedTop` (its reset synchronisers)."""
    top = SiftTop(cfg, descriptors=descriptors, params=params)
    return top, (top if reset is None else ClockedTop(top, DOMAINS))


def _stimulus(frames, cfg: SiftConfig, times=None):
    """``(camera words, edge times)``: :func:`stimulus`, at ``times`` instead of the sensor's if given."""
    words, cam_times = stimulus(frames, cfg)
    return words, (cam_times if times is None else np.asarray(times, dtype=np.int64))


def _run(dut, cfg: SiftConfig, n: int, words, times, *, backend, vcd, every, max_cycles, reset, descriptors):
    """Simulate the camera stimulus until the design is quiet; its :class:`sim.backends.SimResult`."""
    outputs = {f"orimag__{o}": None for o in range(cfg.octaves)} | {"features": None}
    monitors = [p.name for p in status_ports(descriptors)]        # every status port (hdl.status.STATUS)
    if descriptors:
        outputs["descriptors"] = None
    if max_cycles is None:
        # the camera's frames plus three frame times to drain, in edges of the fastest clock
        max_cycles = int((n + 3) * max(cfg.clocks.values()) / cfg.frame_rate) + 100_000
    return simulate(RunSpec(
        dut, {"camera": words}, outputs, cfg.clocks, port_domains=port_domains(cfg), backend=backend,
        monitors=Monitors(monitors, every),
        stop=Stop(max_cycles, QUIET_CYCLES, busy=["busy_pixel", "busy_kp", "busy_orimag"]),
        schedule=Schedule(timed={"camera": times},
                          pulses=None if reset is None else {"rst": ("pixel", reset[0], reset[1])}),
        vcd=None if vcd is None else Vcd(vcd)))


@dataclasses.dataclass
class _Window:
    """Which of a run's results count: all of them, or with a reset, what came after it."""
    n: int                # frames streamed
    every: int            # monitor sampling period, in edges of the pixel clock
    first_frame: int      # the first frame the design saw whole from its (last) reset
    t_after: dict         # {domain: edge after which transfers count}
    ok: np.ndarray        # the pixel-domain monitor samples that count


def _window(res, cfg: SiftConfig, n: int, times, every: int, reset) -> _Window:
    """With a reset, the frames before it and the one it cuts are lost, and so is whatever the design
    produced until the reset synchronisers released (4 pixel clocks after its end)."""
    t_after = {d: 0 for d in DOMAINS}
    first_frame = 0
    if reset is not None:
        t_end = (reset[1] + 4) / cfg.clocks["pixel"]          # + the reset synchronisers' release
        t_after = {d: int(t_end * cfg.clocks[d]) + 1 for d in DOMAINS}
        first_frame = int(np.count_nonzero(times[::cfg.width * cfg.height] <= reset[1] + 4))
    ok = (np.arange(len(res.monitors["camera_status"])) + 1) * every > t_after["pixel"]   # pixel-domain samples
    return _Window(n, every, first_frame, t_after, ok)


def _columns(res, cfg: SiftConfig, name: str, win: _Window):
    """``(counted samples as {field path: array}, final value)`` of the pixel-domain monitor ``name``: the
    samples by field, the final value by its entry's decoder (:data:`hdl.status.STATUS`)."""
    port = status_port(name)
    cols = {k: v[win.ok] for k, v in field_columns(port.shape(cfg), res.monitors[name]).items()}
    return cols, port.decode(cfg, res.monitor_final[name])


def _decode_camera(res, cfg: SiftConfig, win: _Window):
    """The ``camera_status`` monitor: pixels lost per frame (the count the camera interface keeps per frame;
    all of a frame before the reset), its total and overrun flag, the frame period in pixel cycles; and
    the samples of the count of frames that entered the DoG block."""
    col, fin = _columns(res, cfg, "camera_status", win)
    m = win.n - win.first_frame                  # frames the camera interface counts from its (last) reset
    lost = _last_per_index(col[("frames",)] - 1, col[("lost_frame",)], m, None)
    if 1 <= fin["frames"] <= m:
        lost[fin["frames"] - 1] = int(fin["lost_frame"])
    frames_in = col[("frames_in",)]
    return {"camera_lost": [cfg.width * cfg.height] * win.first_frame + lost,
            "camera_overrun": bool(fin["overrun"]), "camera_lost_total": int(fin["lost"]),
            "frame_cycles": _frame_cycles(frames_in, win.every)}, frames_in


def _frame_cycles(frames_in, every: int) -> float:
    """Pixel-domain cycles per frame, between successive frames' last pixels entering the DoG block."""
    ends = [int(np.argmax(frames_in >= j + 1)) for j in range(int(frames_in.max()) if len(frames_in) else 0)]
    return float((ends[-1] - ends[0]) * every / (len(ends) - 1)) if len(ends) >= 2 else 0.0


def _cuts(cfg: SiftConfig, camera_lost: list) -> list:
    """Per frame, :func:`golden.dog.cut_frame` of the pixels the camera delivered."""
    n = len(camera_lost)
    return [cut_frame(cfg.width * cfg.height - v, cfg, followed=k + 1 < n) for k, v in enumerate(camera_lost)]


def _dog_frames(win: _Window, cuts: list, o: int) -> list:
    """The camera frames (after the reset) that gave octave ``o`` DoG words, in order."""
    return [k for k in range(win.first_frame, win.n) if cuts[k][o]["dog"] > 0]


def _kp_frames(cfg: SiftConfig, win: _Window, cuts: list, kp_words: list) -> list:
    """Per octave, the camera frames whose DoG words reached Kp, in order (Kp's frame tags count them)."""
    return [[k for k in _dog_frames(win, cuts, o) if kp_words[k][o] > 0] for o in range(cfg.octaves)]


def _decode_fifo(res, cfg: SiftConfig, win: _Window, cuts: list, frames_in) -> dict:
    """The ``fifo`` monitor (the DoG->Kp FIFOs): per camera frame and octave the maximum occupancy, the
    words dropped and the words written (the prefix Kp received); the totals and flags since reset; the
    sampled levels."""
    col, fin = _columns(res, cfg, "fifo", win)
    fifo_max, fifo_drop, kp_words = ([[0] * cfg.octaves for _ in range(win.n)] for _ in range(3))
    for o in range(cfg.octaves):
        fr = col[(o, "frames")] - 1
        mx = np.maximum(col[(o, "max_level")], col[(o, "level")])
        for j, k in enumerate(_dog_frames(win, cuts, o)):
            sel = np.flatnonzero(fr == j)
            last = j == int(fin[o]["frames"]) - 1
            if len(sel):
                fifo_max[k][o] = int(mx[sel].max())
            # the FIFO's own per-frame counts, as they stood at the frame's end (the next ``first`` clears them)
            fifo_drop[k][o] = _at_frame_end(col[(o, "dropped_frame")], fin[o]["dropped_frame"], sel, last)
            kp_words[k][o] = _at_frame_end(col[(o, "written")], fin[o]["written"], sel, last)
    t_s = (np.flatnonzero(win.ok) + 1) * win.every / cfg.clocks["pixel"]
    return {"fifo_max": fifo_max, "fifo_drop": fifo_drop, "kp_words": kp_words,
            "fifo_max_total": [int(fin[o]["max_level_total"]) for o in range(cfg.octaves)],
            "fifo_overflow": [bool(fin[o]["overflow"]) for o in range(cfg.octaves)],
            "fifo_dropped": [int(fin[o]["dropped"]) for o in range(cfg.octaves)],
            "fifo_trace": {"t_s": t_s, "level": np.stack([col[(o, "level")] for o in range(cfg.octaves)]),
                           "frames_in": frames_in}}


def _at_frame_end(samples, final, sel, last: bool) -> int:
    """A per-frame count at its frame's end: the final value for the last frame, else the last sample
    ``sel`` of the frame (0 without one)."""
    return int(final) if last else (int(samples[sel[-1]]) if len(sel) else 0)


def _decode_kp_stats(res, cfg: SiftConfig) -> dict:
    """The ``kp_stats`` monitor at the end of the run, summed over the Kp cores (its decoder)."""
    return status_port("kp_stats").decode(cfg, res.monitor_final["kp_stats"])


def _decode_orimag(res, cfg: SiftConfig, win: _Window, cuts: list) -> dict:
    """OriMag's streams: per frame and octave the (mag, bin) images (zero beyond what arrived) and the
    results received, each octave's stream split at its ``first`` markers."""
    sizes = [cfg.octave_size(o) for o in range(cfg.octaves)]
    orimag = [[(np.zeros((h, w), np.int32), np.zeros((h, w), np.int32)) for w, h in sizes]
              for _ in range(win.n)]
    counts = [[0] * cfg.octaves for _ in range(win.n)]
    for o, (w, h) in enumerate(sizes):
        f = res.fields(f"orimag__{o}")
        keep = res.transfer_cycles[f"orimag__{o}"] > win.t_after["orimag"]
        d, first = f["data"][keep], f["first"][keep]
        starts = list(np.flatnonzero(first)) + [len(d)]
        frames_o = [k for k in range(win.first_frame, win.n) if cut_pixels(cuts[k][o]["gauss"], w, h) > 0]
        for j, k in enumerate(frames_o):
            seg = d[starts[j]:starts[j + 1]] if j + 1 < len(starts) else d[:0]
            orimag[k][o] = _orimag_images(seg, cfg, w, h)
            counts[k][o] = len(seg)
    return {"orimag": orimag, "orimag_count": counts}


def _orimag_images(seg, cfg: SiftConfig, w: int, h: int):
    """``(mag, bin)`` (h, w) int32 images of OriMag's results ``seg`` in raster order (zero beyond them)."""
    mag = np.zeros(w * h, np.int32)
    ori = np.zeros(w * h, np.int32)
    m = min(len(seg), w * h)
    mag[:m] = seg[:m] & ((1 << cfg.mag_bits) - 1)
    ori[:m] = seg[:m] >> cfg.mag_bits
    return mag.reshape(h, w), ori.reshape(h, w)


def _frames_of(kp_frames: list, octs, tags) -> np.ndarray:
    """Camera frame of each feature (or descriptor) from its octave and Kp's frame tag (which wraps at
    256); -1 for a tag beyond the frames that reached Kp."""
    wraps, out = {}, []
    for o, tag in zip(octs, tags):
        w_, last = wraps.get(o, (0, -1))
        w_ += tag < last
        wraps[o] = (w_, tag)
        j = w_ * 256 + tag
        out.append(kp_frames[o][j] if j < len(kp_frames[o]) else -1)
    return np.array(out, dtype=np.int64)


def _decode_features(res, cfg: SiftConfig, win: _Window, kp_frames: list) -> dict:
    """The feature stream: per camera frame a FEATURE_DTYPE array sorted by (octave, y, x, scale)."""
    fl = feature_layout(cfg)
    lay = data.StructLayout({"feature": fl, "frame": 8})
    keep = res.transfer_cycles["features"] > win.t_after["kp"]
    raw = [int(v) for v, ok in zip(res.outputs["features"], keep) if ok]
    frame_of = _frames_of(kp_frames, [_field(v, fl["octave"]) for v in raw], [_field(v, lay["frame"]) for v in raw])
    cols = {}
    for fname in FEATURE_FIELDS:
        f = fl[fname]
        a = np.array([_field(v, f) for v in raw], dtype=np.int64)
        cols[fname] = _signed(a, f.width) if fname in _SIGNED_FIELDS else a
    out = []
    for k in range(win.n):
        sel = frame_of == k
        arr = np.zeros(int(sel.sum()), FEATURE_DTYPE)
        for fname in FEATURE_FIELDS:
            arr[fname] = cols[fname][sel]
        out.append(arr[np.lexsort((arr["scale"], arr["x"], arr["y"], arr["octave"]))])
    return {"features": out}


def _decode_descriptors(res, top, cfg: SiftConfig, win: _Window, kp_frames, orimag, features) -> dict:
    """The descriptor engine's stream and its ``desc_status`` monitor: per frame its DESCRIPTOR_DTYPE
    records, and the features it left without every descriptor (:func:`undescribed`); its status and
    cycles (see :func:`_desc_cycles`)."""
    keep = res.transfer_cycles["descriptors"] > win.t_after["orimag"]
    words = [int(v) for v, ok in zip(res.outputs["descriptors"], keep) if ok]
    recs, ends = _descriptor_records(words, np.asarray(res.transfer_cycles["descriptors"])[keep], cfg)
    desc = _descriptors_per_frame(recs, kp_frames, win.n)
    status = status_port("desc_status").decode(cfg, res.monitor_final["desc_status"])
    return {"descriptors": desc, "desc_status": status, "desc_cycles": _desc_cycles(status, ends),
            "params": top.params,
            "desc_lost": [undescribed(orimag[k], features[k], desc[k], cfg, top.params) for k in range(win.n)]}


def _descriptor_records(words, cyc, cfg: SiftConfig):
    """``([(feature fields, frame tag, theta, 128 bytes)], [orimag edge of each one's last byte])``: the
    engine's output words grouped into whole descriptors (from a ``first`` byte to a ``last`` one)."""
    shape = descriptor_layout(cfg)
    fl = shape["feature"].shape
    recs, ends = [], []
    cur = None
    for v, c in zip(words, cyc):
        if _field(v, shape["first"]):
            cur = []
        if cur is None:
            continue
        cur.append(_field(v, shape["byte"]))
        if _field(v, shape["last"]):
            if len(cur) == 128:
                fv = _field(v, shape["feature"])
                rec = {k: _field(fv, fl[k]) for k in FEATURE_FIELDS}
                for k in _SIGNED_FIELDS:
                    rec[k] = int(_signed(np.array([rec[k]]), fl[k].width)[0])
                recs.append((rec, _field(v, shape["frame"]), _field(v, shape["theta"]), cur))
                ends.append(int(c))
            cur = None
    return recs, ends


def _descriptors_per_frame(recs, kp_frames, n: int) -> list:
    """The records per camera frame as DESCRIPTOR_DTYPE arrays (sort_descriptors order), each ranked
    within its feature instance (:func:`instance_ranks`)."""
    fo = _frames_of(kp_frames, [r[0]["octave"] for r in recs], [r[1] for r in recs])
    rank = instance_ranks([tuple(r[0].values()) + (r[1],) for r in recs], [r[2] for r in recs])
    out = []
    for k in range(n):
        sel = [(r, q) for r, f, q in zip(recs, fo, rank) if f == k]
        a = np.zeros(len(sel), DESCRIPTOR_DTYPE)
        for i, ((rec, _, th, b), q) in enumerate(sel):
            for name, val in rec.items():
                a[i][name] = val
            a[i]["theta"] = th
            a[i]["rank"] = q
            a[i]["desc"] = b
        out.append(sort_descriptors(a))
    return out


def _desc_cycles(status: dict, ends) -> dict:
    """The engine's orimag-domain cycles: work cycles per descriptor (from its status), the min / max
    between successive descriptors' last bytes, and its per-feature and per-descriptor extremes."""
    nd = max(1, status["descriptors"])
    gaps = np.diff(np.asarray(ends)) if len(ends) > 1 else np.zeros(0)
    return {"work_per_descriptor": status["work_cycles"] / nd,
            "min_between": int(gaps.min()) if len(gaps) else None,
            "max_between": int(gaps.max()) if len(gaps) else None,
            "feature_min": status["feature_cycles_min"], "feature_max": status["feature_cycles_max"],
            "descriptor_min": status["desc_cycles_min"], "descriptor_max": status["desc_cycles_max"]}


def instance_ranks(keys, thetas) -> list[int]:
    """The rank of each descriptor the engine emitted, given its feature's ``keys`` and its ``thetas`` in
    output order: the engine emits a feature's descriptors one after the other, the dominant one first
    (rank 0); a feature Kp emitted twice (the same fields) is described twice, and its second instance
    starts again at rank 0 with an angle its first instance already had."""
    rank, prev, seen = [], None, set()
    for key, th in zip(keys, thetas):
        if key != prev or th in seen:
            seen = set()
        rank.append(len(seen))
        seen.add(th)
        prev = key
    return rank


def undescribed(orimag, feats, desc, cfg: SiftConfig, params) -> int:
    """How many features of ``feats`` (one frame's, FEATURE_DTYPE) the records ``desc`` (DESCRIPTOR_DTYPE,
    ranked per instance as :func:`run_frames` gives them) leave without every descriptor: each feature
    gets one per orientation that :func:`golden.descriptor_int.orientations` finds on ``orimag`` (the
    engine's rule, on the data it had), and a feature Kp emitted twice is counted twice."""
    if len(feats) == 0:
        return 0
    rows, _ = orientations(orimag, feats, cfg, params)
    per = np.bincount(rows, minlength=len(feats))
    have = Counter((tuple(int(d[f]) for f in FEATURE_FIELDS), int(d["rank"])) for d in desc)
    keys = Counter()
    for f, q in zip(feats, per):
        keys[(tuple(int(f[k]) for k in FEATURE_FIELDS), int(q))] += 1
    lost = 0
    for (key, q), m in keys.items():
        complete = min(have[(key, r)] for r in range(q)) if q else m
        lost += m - min(m, complete)
    return lost


def golden_frames(frames, cfg: SiftConfig, run: SystemRun | None = None, base=None):
    """Golden's result for each frame (``golden.pipeline.run``, or ``base``: those results computed
    before); with ``run``, for the part of each frame that reached the hardware in that run (see the
    module docstring): a frame the run took whole is golden's own, a damaged one has the features of the
    centres whose DoG words reached Kp."""
    out = []
    for k, f in enumerate(frames):
        g = golden_pipeline.run(f, cfg) if base is None else copy.copy(base[k])
        if run is not None and not delivered_whole(run, k):
            g.features = detect(g.dogs, cfg, words=run.kp_words[k])[0]
        out.append(g)
    return out


def delivered_whole(run: SystemRun, k: int) -> bool:
    """Did frame ``k`` reach Kp whole: no camera pixel lost, every DoG word of every octave delivered?"""
    cfg = run.cfg
    return run.camera_lost[k] == 0 and all(
        run.kp_words[k][o] == cfg.octave_size(o)[0] * cfg.octave_size(o)[1] for o in range(cfg.octaves))


def frame_losses(run: SystemRun, k: int) -> dict:
    """What frame ``k`` lost, each from its own counter: ``camera_pixels``, ``fifo_words`` (per octave)
    and, with the descriptor engine, ``features_undescribed``."""
    out = {"camera_pixels": int(run.camera_lost[k]), "fifo_words": [int(v) for v in run.fifo_drop[k]]}
    if run.desc_lost is not None:
        out["features_undescribed"] = int(run.desc_lost[k])
    return out


def intact(run: SystemRun, k: int) -> bool:
    """True only when frame ``k`` lost nothing: no camera pixel, no DoG word, no feature's descriptor."""
    loss = frame_losses(run, k)
    return delivered_whole(run, k) and loss["camera_pixels"] == 0 and not any(loss["fifo_words"]) \
        and not loss.get("features_undescribed", 0)


def saturated(run: SystemRun) -> list[str]:
    """The run's loss counters that reached their top (their totals are then lower bounds), and the ones
    whose per-frame counts do not add up to the counter's own total (a loss no frame was charged)."""
    top = (1 << TOTAL_BITS) - 1
    out = []
    if run.camera_lost_total >= top:
        out.append("camera lost")
    elif run.camera_lost_total != sum(run.camera_lost[run.first_frame:]):
        out.append(f"camera lost: frames add up to {sum(run.camera_lost[run.first_frame:])}, the counter says "
                   f"{run.camera_lost_total}")
    for o, v in enumerate(run.fifo_dropped):
        per = sum(fr[o] for fr in run.fifo_drop)
        if v >= top:
            out.append(f"FIFO {o} dropped")
        elif per != v:
            out.append(f"FIFO {o} dropped: frames add up to {per}, the counter says {v}")
    if run.desc_status is not None:
        lay = status_port("desc_status").block_layout(run.cfg)
        total = 0
        for name in ("dropped_full", "dropped_late"):
            total += run.desc_status[name]
            if run.desc_status[name] >= (1 << lay[name].width) - 1:
                out.append(f"descriptor engine {name}")
        if sum(run.desc_lost) != total:
            out.append(f"descriptor engine: frames add up to {sum(run.desc_lost)} features undescribed, "
                       f"its counters say {total} dropped")
    return out


def compare(run: SystemRun, golden: list) -> list[dict]:
    """Per frame: does the RTL equal golden? ``{"features": bool, "orimag": bool, "matches_golden": bool,
    "intact": bool, "detail": str}``. A damaged frame is compared with golden's result for the part that
    arrived (:func:`golden_frames` with ``run``): its features, and the OriMag results received, which
    must be a prefix of golden's. Descriptors are compared feature by feature: every record the engine
    emitted must be golden's for its feature, and the features it left without their descriptors must
    be exactly the ones it counted (``features_undescribed``): a counted drop is a loss, not a difference."""
    cfg = run.cfg
    out = []
    for k, g in enumerate(golden):
        whole = delivered_whole(run, k)
        feat_ok = np.array_equal(run.features[k], g.features)
        cut = cut_frame(cfg.width * cfg.height - run.camera_lost[k], cfg, followed=k + 1 < run.n_frames)
        om_ok = True
        for o in range(cfg.octaves):
            w, h = cfg.octave_size(o)
            want = cut_pixels(cut[o]["gauss"], w, h)
            got = run.orimag_count[k][o]
            mag, ori = (a.ravel()[:want] for a in run.orimag[k][o])
            om_ok &= got == want and np.array_equal(mag, g.orimag[o][0].ravel()[:want]) \
                and np.array_equal(ori, g.orimag[o][1].ravel()[:want])
        detail = []
        if not feat_ok:
            detail.append(f"features: RTL {len(run.features[k])} vs golden {len(g.features)}")
        if not om_ok:
            detail.append("OriMag images differ")
        entry = {"features": bool(feat_ok), "orimag": bool(om_ok), "matches_golden": bool(feat_ok and om_ok),
                 "intact": intact(run, k), "losses": frame_losses(run, k)}
        if run.descriptors is not None:
            # golden.descriptor_int on golden's features and OriMag images (on a damaged frame: on the
            # ones the hardware received)
            src = (g.orimag, g.features) if whole else (run.orimag[k], run.features[k])
            want = descriptor_records(src[0], src[1], cfg, run.params)
            got = run.descriptors[k]
            extra = Counter(r.tobytes() for r in got) - Counter(r.tobytes() for r in want)
            missing = undescribed(src[0], src[1], got, cfg, run.params)
            d_ok = not extra and missing == run.desc_lost[k]
            if extra:
                detail.append(f"descriptors: {sum(extra.values())} of the RTL's {len(got)} are not golden's")
            if missing != run.desc_lost[k]:
                detail.append(f"descriptors: {missing} features of golden's {len(src[1])} lack theirs, "
                              f"the run counted {run.desc_lost[k]}")
            entry["descriptors"] = bool(d_ok)
            entry["descriptors_emitted"] = int(len(got))
            entry["matches_golden"] = bool(entry["matches_golden"] and d_ok)
        entry["detail"] = "; ".join(detail)
        out.append(entry)
    return out


def frame_report(run: SystemRun, k: int, records: list, check: dict | None) -> dict:
    """One entry of the JSON ``frames`` list: the features, FIFO maxima, what the frame lost (each from
    its per-frame counter: ``fifo_overflows`` per octave, ``camera_overruns``, and with descriptors
    ``features_undescribed``), ``intact`` (nothing lost) and ``matches_golden``."""
    n = run.n_frames
    rep = {
        "features": records,
        "fifo_max_occupancy": run.fifo_max[k],
        "fifo_overflows": run.fifo_drop[k],
        "camera_overruns": run.camera_lost[k],
        "cycles": {d: c / n for d, c in run.cycles.items()},
        "intact": intact(run, k),
        "matches_golden": None if check is None else check["matches_golden"],
    }
    if run.desc_lost is not None:
        rep["features_undescribed"] = int(run.desc_lost[k])
    return rep


def run_losses(run: SystemRun) -> dict:
    """The JSON's top-level ``losses``: each loss counter's total since reset beside the sum of its
    per-frame counts, and the counters that saturated or do not add up (:func:`saturated`)."""
    out = {"camera_pixels": {"total": run.camera_lost_total, "frames": [int(v) for v in run.camera_lost]},
           "fifo_words": {"total": list(run.fifo_dropped),
                          "frames": [[int(v) for v in fr] for fr in run.fifo_drop]}}
    if run.desc_lost is not None:
        st = run.desc_status
        out["features_undescribed"] = {"total": int(st["dropped_full"] + st["dropped_late"]),
                                       "queue_full": int(st["dropped_full"]), "late": int(st["dropped_late"]),
                                       "frames": [int(v) for v in run.desc_lost]}
    out["frames_damaged"] = [k for k in range(run.n_frames) if not intact(run, k)]
    out["unaccounted"] = saturated(run)
    return out
