"""Facts read back from emitted Verilog text, for tests that check a block's documented structure
against what it elaborates to (not against the formula that documents it)."""

import re


def memory_bits(text: str) -> int:
    """Bits of every memory array (``reg [hi:lo] name [d1:d0];``) in Verilog text."""
    return sum((int(a) - int(b) + 1) * (abs(int(c) - int(d)) + 1)
               for a, b, c, d in re.findall(r"reg \[(\d+):(\d+)\] \w+ \[(\d+):(\d+)\];", text))
