"""The Kp block (III-A, III-B, IV-C3, Fig. 8) and its input path (Fig. 3): ``fifo`` (the DoG->Kp FIFOs),
``arbiter`` (lowest octave first), ``rowstore`` (the row buffers and the 3x3 window), ``extremum`` (the
26-neighbour test), ``refine`` (eq. 4-7 arithmetic: derivatives, schedules, widths), ``multipliers`` (the
three shared multipliers), ``divider`` (the offset dividers and the move decision), ``counters`` (the
cycle accounting), ``core`` (the sequencing state machine) and ``block`` (all of it assembled)."""

from .arbiter import LowestFirstArbiter, arbiter_layout
from .block import FRAME_BITS, KpBlock
from .core import Kp, divider_schedule, kp_cycles
from .counters import KpCounters
from .divider import OffsetDividers
from .extremum import Extreme, own_pixel_test
from .fifo import KpFifo
from .multipliers import SharedMultipliers
from .refine import CHECK_PROGRAM, SOLVE_PROGRAM, Derivatives, kp_widths
from .rowstore import RowStore

__all__ = ["Kp", "kp_cycles", "divider_schedule", "KpBlock", "FRAME_BITS", "KpFifo", "LowestFirstArbiter",
           "arbiter_layout", "Extreme", "own_pixel_test", "Derivatives", "kp_widths", "SOLVE_PROGRAM",
           "CHECK_PROGRAM", "RowStore", "SharedMultipliers", "OffsetDividers", "KpCounters"]
