"""The descriptor stage's parameters (:class:`DescriptorParams`), shared by the float descriptor
(:mod:`golden.descriptor`, the reference) and the integer one (:mod:`golden.descriptor_int`, the
specification of a hardware engine), which dispatch on ``arithmetic``."""

from __future__ import annotations

from dataclasses import dataclass

from .config import PRESET_TABLE

__all__ = ["DescriptorParams", "DEFAULT_PARAMS", "DESCRIPTOR_PRESETS"]


@dataclass(frozen=True)
class DescriptorParams:
    region: int = 16            #: samples per side of the region (16 x 16, III-C)
    subregions: int = 4         #: 4 x 4 sub-regions
    desc_bins: int = 8          #: orientation bins per sub-region
    ori_sigma: float = 4.0      #: Gaussian distance weight of the orientation histogram (grid units)
    ori_smooth: int = 2         #: passes of circular [1,1,1]/3 smoothing of the 36-bin histogram
    desc_sigma: float = 8.0     #: Gaussian window of the descriptor (grid units), Lowe: half the width
    mag_interp: str = "bilinear"  #: "bilinear" or "nearest" sampling of the magnitude image
    scale_region: bool = True   #: stretch the region with the feature's scale inside the octave
    spacing: float = 1.0        #: grid step in octave pixels (1 = the paper's 16x16-pixel region)
    clamp: float = 0.2          #: Lowe's illumination clamp
    root: bool = True           #: RootSIFT: square root of the L1-normalised descriptor (see the module docstring)
    quant: float = 512.0        #: byte quantisation factor
    #: Lowe's extra orientations: every other local peak of the smoothed histogram reaching
    #: ``ori_peaks`` times the highest gives one more descriptor of the same feature at that peak
    #: (Lowe: 0.8; docs/design.md "Deviations from the paper"). 0 = one orientation per feature (the paper).
    ori_peaks: float = 0.8
    #: "float" (this module, float64: the reference) or "int" (:mod:`golden.descriptor_int`, the
    #: fixed-point specification of a hardware descriptor engine); :func:`descriptors` dispatches on it.
    arithmetic: str = "float"

    def __post_init__(self):
        if self.arithmetic not in ("float", "int"):
            raise ValueError(f"arithmetic must be 'float' or 'int', got {self.arithmetic!r}")
        if self.mag_interp not in ("bilinear", "nearest"):
            raise ValueError(f"mag_interp must be 'bilinear' or 'nearest', got {self.mag_interp!r}")
        if self.region % self.subregions:
            raise ValueError(f"region ({self.region}) must be a multiple of subregions ({self.subregions})")


DEFAULT_PARAMS = DescriptorParams()

#: The software stage's half of :data:`golden.config.PRESET_TABLE` (derived; edit the table): preset name
#: -> the descriptor parameters it changes (``paper``: the paper's 16x16-pixel region and the plain SIFT
#: descriptor; ``{}`` for the presets that change only the hardware).
DESCRIPTOR_PRESETS = {name: dict(p.descriptor) for name, p in PRESET_TABLE.items()}
