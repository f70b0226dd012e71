"""The whole golden pipeline on one frame: DoG -> OriMag and Kp (Fig. 3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dog as _dog
from . import kp as _kp
from . import orimag as _orimag
from .config import SiftConfig

__all__ = ["GoldenFrame", "run"]


@dataclass
class GoldenFrame:
    gauss: list        # per octave (scales, H, W) uint8
    dogs: list         # per octave (dog_count, H, W) int16
    orimag: list       # per octave (mag, bin) int32 images
    features: np.ndarray
    kp_stats: list     # per octave golden.kp.KpStats


def run(img: np.ndarray, cfg: SiftConfig) -> GoldenFrame:
    gauss, dogs = _dog.pyramid(img, cfg)
    om = _orimag.orimag_pyramid(gauss, cfg)
    feats, stats = _kp.detect(dogs, cfg)
    return GoldenFrame(gauss, dogs, om, feats, stats)
