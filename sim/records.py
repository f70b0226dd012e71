"""Feature lists as JSON records (the ``features`` of every report, the stable keys README "JSON reports" lists)."""

from __future__ import annotations

import math

import numpy as np

from golden.config import SiftConfig
from golden.features import feature_positions

__all__ = ["feature_records"]


def feature_records(feats: np.ndarray, cfg: SiftConfig, angles=None, index=None) -> list[dict]:
    """JSON records of a feature array: input-image ``x``/``y`` (sub-pixel), ``octave``, ``scale``,
    the feature's blur ``sigma`` in input pixels, and the raw fixed-point fields the hardware emits.

    ``angles`` (radians): one per descriptor, of feature ``index[j]`` (default: one per feature), the
    dominant orientation first (:func:`golden.descriptor.descriptors`): ``orientation_deg`` is the
    dominant one, ``extra_orientations_deg`` the further peaks (Lowe's extra orientations), if any."""
    xi, yi, xo, yo, sf = feature_positions(feats, cfg.kp_frac_bits)
    per = None
    if angles is not None:
        index = np.arange(len(angles)) if index is None else np.asarray(index)
        per = [[] for _ in range(len(feats))]
        for j, k in enumerate(index):
            per[int(k)].append(round(math.degrees(float(angles[j])) % 360.0, 3))
    out = []
    for k, f in enumerate(feats):
        o = int(f["octave"])
        # DoG s lies between G(s) and G(s+1): its blur is the geometric mean of the two.
        sigma = cfg.sigma0 * 2.0 ** ((float(sf[k]) + 0.5) / cfg.intervals) * 2 ** o
        rec = {"x": round(float(xi[k]), 4), "y": round(float(yi[k]), 4), "octave": o, "scale": int(f["scale"]),
               "sigma": round(sigma, 4), "x_octave": int(f["x"]), "y_octave": int(f["y"]),
               "off_x": int(f["off_x"]), "off_y": int(f["off_y"]), "off_s": int(f["off_s"]),
               "contrast": int(f["contrast"]), "moves": int(f["moves"])}
        if per is not None and per[k]:
            rec["orientation_deg"] = per[k][0]
            if len(per[k]) > 1:
                rec["extra_orientations_deg"] = per[k][1:]
        out.append(rec)
    return out
