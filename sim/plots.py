"""Every PNG plot of siftrtl: features on a frame, matches (Fig. 11), FIFO levels over time, DoG images
(Fig. 10), bar charts of ablations, the sweeps, the Pareto front of an exploration."""

from __future__ import annotations

import math
import pathlib

import numpy as np

from synth.files import OutputError, atomic_output, check_writable

__all__ = ["plot_features", "plot_matches", "plot_fifo", "plot_dogs", "plot_bars", "plot_sweep_fifo",
           "plot_sweep_bits", "plot_accuracy", "plot_pareto", "check_plot", "plot_format", "rate_limits",
           "rate_label"]


def _plt():
    import matplotlib  # heavy: only for --plot (matplotlib ~0.2-0.5 s to import)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_format(path) -> str:
    """The image format of ``path``, from its extension (``png`` without one), as savefig names it."""
    return pathlib.Path(path).suffix[1:].lower() or "png"


def check_plot(path) -> pathlib.Path:
    """Fail with :class:`synth.files.OutputError` before any work when ``path`` cannot be written or
    names a format matplotlib cannot write."""
    from matplotlib.backend_bases import FigureCanvasBase  # heavy: only for --plot

    formats = FigureCanvasBase.get_supported_filetypes()
    fmt = plot_format(path)
    if fmt not in formats:
        raise OutputError(f"{path}: matplotlib cannot write .{fmt} images (it writes {', '.join(sorted(formats))})")
    return check_writable(path)


def _save(fig, path, **kw) -> None:
    """``fig.savefig`` through :func:`synth.files.atomic_output`, then close ``fig``: no half-written
    plot under ``path`` if saving fails. The format is passed explicitly (the temporary name keeps the
    extension too), so a ``path`` without one is a PNG as with savefig itself."""
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format=plot_format(path), **kw)
    finally:
        _plt().close(fig)


def rate_limits(values, margin: float = 0.15, min_span: float = 0.02) -> tuple[float, float]:
    """y-limits for rates in [0, 1] fitted to ``values`` (None ignored): their range widened by
    ``margin`` of itself on each side (at least ``min_span`` in all), clipped to [0, 1]. A 0-1 axis
    hides differences of a few points between rates of 0.9 to 0.95."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return 0.0, 1.0
    lo, hi = min(v), max(v)
    pad = max((hi - lo) * margin, (min_span - (hi - lo)) / 2)
    lo, hi = max(0.0, lo - pad), min(1.0, hi + pad)
    if hi - lo < min_span:           # against a bound of [0, 1]: widen on the other side
        lo, hi = (max(0.0, hi - min_span), hi) if hi >= 1.0 else (lo, min(1.0, lo + min_span))
    return lo, hi


def rate_label(label: str, limits, percent: bool = False) -> str:
    """``label``, saying where the axis starts when it does not start at 0 (``limits`` as fractions;
    ``percent``: the axis shows them as percentages)."""
    lo = limits[0]
    if lo <= 0:
        return label
    return f"{label} (axis from {100 * lo:.0f} %, not 0)" if percent else f"{label} (axis from {lo:.2f}, not 0)"


def plot_features(path, frame: np.ndarray, records: list[dict], title: str = "") -> None:
    """The frame with each feature drawn as a circle of radius 3 sigma and its orientation."""
    plt = _plt()
    h, w = frame.shape
    fig, ax = plt.subplots(figsize=(w / 50, h / 50 + 0.4), dpi=100)
    ax.imshow(frame, cmap="gray", vmin=0, vmax=255)
    colours = ["#ff3b30", "#34c759", "#0a84ff", "#ffcc00", "#af52de"]
    for r in records:
        c = colours[r["octave"] % len(colours)]
        rad = 3 * r.get("sigma", 1.0)
        ax.add_patch(plt.Circle((r["x"], r["y"]), rad, fill=False, color=c, lw=0.8))
        if "orientation_deg" in r:
            a = math.radians(r["orientation_deg"])
            ax.plot([r["x"], r["x"] + rad * math.cos(a)], [r["y"], r["y"] + rad * math.sin(a)], color=c, lw=0.8)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    ax.set_title(title or f"{len(records)} features (red/green/blue = octave 0/1/2)", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def plot_matches(path, img_a, img_b, pairs, correct=None, title: str = "") -> None:
    """A and B side by side with a line per match (like the paper's Fig. 11); wrong ones in red."""
    plt = _plt()
    h = max(img_a.shape[0], img_b.shape[0])
    canvas = np.zeros((h, img_a.shape[1] + img_b.shape[1]), np.uint8)
    canvas[:img_a.shape[0], :img_a.shape[1]] = img_a
    canvas[:img_b.shape[0], img_a.shape[1]:] = img_b
    fig, ax = plt.subplots(figsize=(canvas.shape[1] / 60, h / 60 + 0.4), dpi=100)
    ax.imshow(canvas, cmap="gray", vmin=0, vmax=255)
    off = img_a.shape[1]
    for k, (xa, ya, xb, yb) in enumerate(pairs):
        ok = True if correct is None else bool(correct[k])
        ax.plot([xa, xb + off], [ya, yb], color="#ffffff" if ok else "#ff3b30", lw=0.7, alpha=0.9)
    ax.set_axis_off()
    ax.set_title(title or f"{len(pairs)} matches", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def plot_fifo(path, run, depths) -> None:
    """Each DoG->Kp FIFO's level over time, with its depth and maximum (a logic-analyser view)."""
    plt = _plt()
    tr = run.fifo_trace
    t_ms = tr["t_s"] * 1e3
    n = len(depths)
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.8 * n + 0.6), sharex=True, dpi=100)
    axes = [axes] if n == 1 else list(axes)
    for o, ax in enumerate(axes):
        lv = tr["level"][o]
        ax.step(t_ms, lv, where="post", lw=0.7, color="#0a84ff")
        ax.axhline(depths[o], color="#ff3b30", lw=0.8, ls="--", label=f"depth {depths[o]}")
        mx = int(lv.max()) if len(lv) else 0
        ax.axhline(mx, color="#34c759", lw=0.8, ls=":", label=f"max {max(mx, run.fifo_max_total[o])}")
        ax.set_ylabel(f"octave {o}")
        ax.set_ylim(0, max(depths[o], mx) * 1.1 + 1)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("time at the configured clocks (ms)")
    fig.suptitle(f"DoG->Kp FIFO occupancy, {run.n_frames} frame(s); dropped {run.fifo_dropped}", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def plot_dogs(path, dogs0, cfg, scales=(0, 1, 2)):
    """Octave 0's DoG images like Fig. 10: zero (black) shown white, larger values darker."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(scales), figsize=(3.3 * len(scales), 2.8), dpi=100)
    for ax, s in zip(np.atleast_1d(axes), scales):
        d = np.abs(dogs0[s].astype(np.int32))
        ax.imshow(d, cmap="gray_r", vmin=0, vmax=max(1, int(np.percentile(d, 99.5))))
        ax.set_title(f"D{s} (octave 0)", fontsize=8)
        ax.set_axis_off()
    fig.suptitle(f"DoG images, {cfg.dog_bits}-bit {'signed' if cfg.dog_signed else 'unsigned'} "
                 "(black pixels shown white, as Fig. 10)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def plot_bars(path, labels, series: dict, title, ylabel="", ylim=None, rate=False):
    """Grouped bars, one group per label and one bar per series. ``rate``: the values are rates in
    [0, 1] and the y axis is fitted to them (:func:`rate_limits`, said in the label when it does not
    start at 0) unless ``ylim`` is given."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(labels) + 2), 3.2), dpi=100)
    n = len(series)
    x = np.arange(len(labels))
    for k, (name, vals) in enumerate(series.items()):
        ax.bar(x + (k - (n - 1) / 2) * 0.8 / n, [v if v is not None else 0 for v in vals], 0.8 / n, label=name)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=7, rotation=20)
    if rate and not ylim:
        ylim = rate_limits([v for vals in series.values() for v in vals])
        ylabel = rate_label(ylabel, ylim)
    ax.set_ylabel(ylabel)
    if ylim:
        ax.set_ylim(*ylim)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def plot_sweep_fifo(path, pts, order, size, octaves, worst, worst_need) -> None:
    """FIFO depth sweep: max occupancy (with the depth dotted) and words dropped per point."""
    w, h = size
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.4), dpi=100)
    lab = ["/".join(map(str, p["depths"])) for p in pts]
    x = np.arange(len(pts))
    for o in range(octaves):
        a1.plot(x, [p["max_occupancy"][o] for p in pts], "o-", label=f"octave {o} max")
        a1.plot(x, [p["depths"][o] for p in pts], ":", color=f"C{o}", lw=0.8)
        a2.plot(x, [p["dropped"][o] for p in pts], "o-", label=f"octave {o}")
    for ax, t in ((a1, "max occupancy (dotted: depth)"), (a2, "words dropped")):
        ax.set_xticks(x)
        ax.set_xticklabels(lab, fontsize=7, rotation=20)
        ax.set_xlabel("FIFO depths")
        ax.set_title(t, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(f"FIFO depth sweep, {len(order)} frames {w}x{h} (worst: {worst} needs {worst_need})", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def plot_sweep_bits(path, pts, n_images, n_transforms) -> None:
    """DoG width sweep: features per frame (bars) and correct-match rate (line) per point."""
    plt = _plt()
    fig, a1 = plt.subplots(figsize=(6, 3.4), dpi=100)
    x = np.arange(len(pts))
    a1.bar(x, [p["features_per_frame"] for p in pts], color="#9ecae1", label="features/frame")
    a1.set_ylabel("features per frame")
    a2 = a1.twinx()
    rates = [p["correct_rate"] for p in pts]
    a2.plot(x, rates, "o-", color="#d62728", label="correct-match rate")
    lim = rate_limits(rates)
    a2.set_ylim(*lim)
    a2.set_ylabel(rate_label("correct-match rate", lim))
    a1.set_xticks(x)
    a1.set_xticklabels([("signed " if p["signed"] else "") + f"{p['bits']} bit" for p in pts], fontsize=7)
    a1.set_title(f"DoG width vs features and correct matches ({n_images} images x {n_transforms} transforms)",
                 fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def plot_accuracy(path, result: dict) -> None:
    """Correct-match rate and correct matches per ratio, golden beside OpenCV (``evaluate`` result)."""
    plt = _plt()
    avg = result["average"]
    ratios = list(next(iter(avg.values()))["by_ratio"])
    x = [float(r) for r in ratios]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    rates = []
    for m, label, style in (("golden", "golden (= RTL)", "o-"), ("opencv", "OpenCV SIFT", "s--")):
        if m not in avg:
            continue
        rates += [avg[m]["by_ratio"][r]["rate"] for r in ratios]
        a1.plot(x, [100 * avg[m]["by_ratio"][r]["rate"] for r in ratios], style, label=label)
        a2.plot(x, [avg[m]["by_ratio"][r]["correct"] for r in ratios], style, label=label)
    lim = rate_limits(rates)
    a1.set_ylim(100 * lim[0], 100 * lim[1])
    a1.set(xlabel="ratio", ylabel=rate_label("correct-match rate (%)", lim, percent=True), title="rate")
    a2.set(xlabel="ratio", ylabel="correct matches", title="correct matches")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"{result['set']} set, {len(result['pairs'])} pairs")
    fig.tight_layout()
    _save(fig, path, dpi=100)

def plot_pareto(path, points: list[dict], title: str, ylabel: str) -> None:
    """Accuracy against ALUTs (left) and RAM bits (right), one marker per point: the Pareto front (best
    accuracy for its ALUTs *and* RAM) filled and labelled, the rest hollow grey, the 2-D front of each
    panel as a step line, the ``default`` and ``paper`` references as a star and a diamond.

    ``points``: dicts with ``label`` (short: written beside front and reference points), ``accuracy``,
    ``aluts``, ``ram_bits``, ``front`` (bool) and ``mark`` (None, "default" or "paper")."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), dpi=100, sharey=True)
    style = {"default": ("*", "#ff9f0a", 180), "paper": ("D", "#af52de", 70)}
    for ax, xk, xl in ((axes[0], "aluts", "ALUTs (Yosys estimate)"), (axes[1], "ram_bits", "RAM bits")):
        xs = np.array([p[xk] for p in points], dtype=float)
        ys = np.array([p["accuracy"] for p in points], dtype=float)
        on = np.array([p["front"] for p in points], dtype=bool)
        ax.scatter(xs[~on], ys[~on], s=28, facecolors="none", edgecolors="#8e8e93", lw=0.8, label="dominated")
        ax.scatter(xs[on], ys[on], s=34, color="#0a84ff", zorder=3, label="Pareto front (ALUTs and RAM)")
        # this panel's own 2-D front: the best accuracy reachable at or below each x
        idx = np.lexsort((-ys, xs))
        best, fx, fy = -np.inf, [], []
        for i in idx:
            if ys[i] > best:
                best = ys[i]
                fx.append(xs[i])
                fy.append(ys[i])
        if fx:
            ax.step(fx, fy, where="post", color="#0a84ff", lw=0.8, alpha=0.6)
        for p, x, y in zip(points, xs, ys):
            if p.get("mark") in style:
                m, c, s = style[p["mark"]]
                ax.scatter([x], [y], marker=m, s=s, color=c, edgecolors="black", lw=0.5, zorder=4,
                           label=f"{p['mark']} preset")
            if p["front"] or p.get("mark"):
                ax.annotate(p["label"], (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6.5,
                            color="#3a3a3c")
        ax.set_xlabel(xl)
        ax.grid(alpha=0.3)
        h, lab = ax.get_legend_handles_labels()
        keep = dict(zip(lab, h))
        ax.legend(keep.values(), keep.keys(), fontsize=7, loc="lower right")
    axes[0].set_ylabel(ylabel)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    _save(fig, path)
