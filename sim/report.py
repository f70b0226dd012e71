"""Reports: feature lists as JSON records and the PNG plots of the command line."""

from __future__ import annotations

import math

import numpy as np

from golden.config import SiftConfig
from golden.features import feature_positions

__all__ = ["feature_records", "plot_features", "plot_matches"]


def feature_records(feats: np.ndarray, cfg: SiftConfig, angles=None) -> list[dict]:
    """JSON records of a feature array: input-image ``x``/``y`` (sub-pixel), ``octave``, ``scale``,
    the feature's blur ``sigma`` in input pixels, and the raw fixed-point fields the hardware emits."""
    xi, yi, xo, yo, sf = feature_positions(feats, cfg.kp_frac_bits)
    out = []
    for k, f in enumerate(feats):
        o = int(f["octave"])
        # DoG s lies between G(s) and G(s+1): its blur is the geometric mean of the two.
        sigma = cfg.sigma0 * 2.0 ** ((float(sf[k]) + 0.5) / cfg.intervals) * 2 ** o
        rec = {"x": round(float(xi[k]), 4), "y": round(float(yi[k]), 4), "octave": o, "scale": int(f["scale"]),
               "sigma": round(sigma, 4), "x_octave": int(f["x"]), "y_octave": int(f["y"]),
               "off_x": int(f["off_x"]), "off_y": int(f["off_y"]), "off_s": int(f["off_s"]),
               "contrast": int(f["contrast"]), "moves": int(f["moves"])}
        if angles is not None:
            rec["orientation_deg"] = round(math.degrees(float(angles[k])) % 360.0, 3)
        out.append(rec)
    return out


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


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
    fig.savefig(path)
    plt.close(fig)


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
    fig.savefig(path)
    plt.close(fig)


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
    fig.savefig(path)
    plt.close(fig)
