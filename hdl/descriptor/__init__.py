"""On-chip descriptor engine (the paper's "feature camera"): :class:`DescriptorEngine` computes the
dominant orientation and the 128-byte descriptor of every feature, bit-exact with
:mod:`golden.descriptor_int`, from OriMag's streams (:class:`~.window.OctaveWindow`) and Kp's features."""

from .engine import DescriptorEngine, check_params, descriptor_pass_cycles, feature_cycles, sampling_pass_cycles
from .window import OctaveWindow

__all__ = ["DescriptorEngine", "OctaveWindow", "check_params", "descriptor_pass_cycles", "feature_cycles",
           "sampling_pass_cycles"]
