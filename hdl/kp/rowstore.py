"""The row store of the Kp block: per octave a circular buffer of DoG rows, the position of the incoming
word, the own-pixel scale test stored with each word, and the 3x3 window read around a point.

:class:`RowStore` is the memory half of :class:`hdl.kp.core.Kp` (whose docstring explains the row lag:
the centre processed when word (x, y) arrives is (x, y - L)); it is exact storage, so its reference is
the DoG stack itself: the window loaded around (x, y) of octave o equals ``d[:, y-1:y+2, x-1:x+2]`` of
that octave's stack (``tests/test_hdl_kp_parts.py``).
"""

from __future__ import annotations

from amaranth.hdl import Array, Const, Module, Mux, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..layouts import dog_layout, dog_shape
from .extremum import own_pixel_test

__all__ = ["RowStore", "LOAD_STEPS", "row_store_bits"]

#: Reads of one window load: the 3x3 pixels, row by row. A load lasts ``LOAD_STEPS + 1`` cycles (the
#: first issues the first read, each next one captures a pixel and issues the next read).
LOAD_STEPS = 9


def row_store_bits(cfg, sizes) -> int:
    """Memory bits of a :class:`RowStore` for octaves of ``sizes``: per octave ``rows`` rows of ``width``
    words of ``dog_count`` DoG values and their ``dog_count - 2`` own-pixel test bits."""
    n = cfg.dog_count
    return (2 * cfg.window_rows + 4) * sum(w for w, _ in sizes) * (n * cfg.dog_bits + n - 2)


class RowStore(wiring.Component):
    """Row buffers, position tracking and window loading for the octaves of one Kp core.

    ``sizes``: ``(width, height)`` of each octave served, in the order of the input ``octave`` index.
    Per octave one ``lib.memory.Memory`` (synchronous read) of ``rows = 2*window_rows + 4`` rows of
    ``width`` words (all ``dog_count`` scales of one pixel per word), and a second one, as deep, of the
    ``dog_count - 2`` own-pixel scale test bits of each word (:func:`~hdl.kp.extremum.own_pixel_test`).

    Write side: ``word`` (a :func:`~hdl.layouts.dog_layout` word) of octave ``octave``, taken when
    ``write`` is high. Per octave, x/y counters and the row slot: a word with ``first`` restarts the
    octave at (0, 0), ``eol`` ends a line; words before the first ``first`` after reset are not stored.
    Combinational from the inputs: ``x``, ``y``, ``slot`` = the centre (x, y - L) of the incoming word
    (``L = cfg.kp_lag``) and its row slot, ``interior`` = the word is stored and that centre is at least
    ``kp_border`` from every edge (a candidate position).

    Read side: ``rd_octave`` selects the octave. ``pre`` = the stored own-pixel test of the centre of
    that octave's *next* word in its row, read ahead into a register: valid from the second cycle after a
    ``write`` of the octave (the cycle after that next word is taken, at the earliest); after a row's last
    word it is not (the next row's first word is a border word: ``kp_border >= 2``).
    The window around column ``win_x`` of row slot ``win_slot``: ``load`` restarts a load, ``step``
    advances it (``LOAD_STEPS + 1`` steps from a restart: the first issues the first read, each next one
    captures one pixel into ``window`` (registers; ``window[3*dy + dx]`` = pixel (x+dx-1, y+dy-1));
    ``loaded`` is high in the cycle whose step is the last (it captures the last pixel). ``slot_up``
    / ``slot_down``: the slots of the rows above and below ``win_slot`` (circularly).
    """

    def __init__(self, cfg, sizes):
        self.cfg = cfg
        self.sizes = tuple(sizes)
        self.rows = 2 * cfg.window_rows + 4
        self.lag = cfg.kp_lag
        n, nocts = cfg.dog_count, len(self.sizes)
        self.word_shape = data.ArrayLayout(dog_shape(cfg), n)
        wmax = max(w for w, _ in self.sizes)
        hmax = max(h for _, h in self.sizes)
        self.memory_bits = row_store_bits(cfg, self.sizes)
        octave = unsigned(max(1, (nocts - 1).bit_length()))
        super().__init__({
            "word": In(dog_layout(cfg)), "octave": In(octave), "write": In(1),
            "x": Out(range(wmax + 1)), "y": Out(range(hmax + 1)), "slot": Out(range(self.rows)),
            "interior": Out(1),
            "rd_octave": In(range(max(2, nocts))), "pre": Out(n - 2),
            "win_x": In(range(wmax + 1)), "win_slot": In(range(self.rows)), "load": In(1), "step": In(1),
            "window": Out(data.ArrayLayout(self.word_shape, 9)), "loaded": Out(1),
            "slot_up": Out(range(self.rows)), "slot_down": Out(range(self.rows)),
        })

    def elaborate(self, platform):
        m = Module()
        R = self.rows
        bases = [Array(Const(k * w, range(R * w)) for k in range(R)) for w, _ in self.sizes]
        rd_addr = [Signal(range(R * w), name=f"rd_addr{o}") for o, (w, _) in enumerate(self.sizes)]
        rdata = Signal(self.word_shape)
        pre_next = self._write_side(m, bases, rd_addr, rdata)
        with m.Switch(self.rd_octave):
            for o in range(len(self.sizes)):
                with m.Case(o):
                    m.d.comb += self.pre.eq(pre_next[o])
        self._window(m, bases, rd_addr, rdata)
        return m

    def _write_side(self, m, bases, rd_addr, rdata):
        """The memories, the position counters, the writes and the pre-test read-ahead; returns the
        per-octave read-ahead registers."""
        cfg = self.cfg
        n, R, L, b = cfg.dog_count, self.rows, self.lag, cfg.kp_border
        word, i_oc = self.word, self.octave
        wmax = max(w for w, _ in self.sizes)
        hmax = max(h for _, h in self.sizes)
        cur_x = Signal(range(wmax + 1))
        cur_y = Signal(range(hmax + 1))
        cur_slot = Signal(range(R))
        cur_ok = Signal()          # the word has a place in a synchronised frame
        m.d.comb += [self.x.eq(cur_x), self.y.eq(cur_y - L),
                     self.slot.eq(Mux(cur_slot >= L, cur_slot - L, cur_slot + R - L))]
        # The 26-neighbour test of scale s includes D_s against D_(s-1) and D_(s+1) of the same pixel,
        # which the incoming word holds itself; it is stored with the word, so a centre failing it at
        # every middle scale is rejected from one read, without loading its window (Kp's PRE).
        pre_in = own_pixel_test(m, word, cfg)
        ports, pre_next = [], []
        for o, (w, _) in enumerate(self.sizes):
            mem = Memory(shape=self.word_shape, depth=R * w, init=[])
            m.submodules[f"rows{o}"] = mem
            pmem = Memory(shape=unsigned(n - 2), depth=R * w, init=[])
            m.submodules[f"pre{o}"] = pmem
            rp, prp = mem.read_port(domain="sync"), pmem.read_port(domain="sync")
            ports.append((mem.write_port(domain="sync"), pmem.write_port(domain="sync"), prp))
            m.d.comb += rp.addr.eq(rd_addr[o])
            with m.If(self.rd_octave == o):
                m.d.comb += rdata.eq(rp.data)
            pre_next.append(Signal(n - 2, name=f"pre_next{o}"))
            pre_cap = Signal(name=f"pre_cap{o}")        # a read-ahead lands this cycle
            m.d.sync += pre_cap.eq(self.write & cur_ok & (i_oc == o))
            with m.If(pre_cap):
                m.d.sync += pre_next[o].eq(prp.data)
        with m.Switch(i_oc):
            for o, ((w, h), (wp, pwp, prp)) in enumerate(zip(self.sizes, ports)):
                xs = Signal(range(w + 1), name=f"x{o}")
                ys = Signal(range(h + 1), name=f"y{o}")
                yslot = Signal(range(R), name=f"yslot{o}")
                synced = Signal(name=f"synced{o}")
                with m.Case(o):
                    with m.If(word.first):
                        m.d.comb += [cur_x.eq(0), cur_y.eq(0), cur_slot.eq(0), cur_ok.eq(1)]
                    with m.Else():
                        m.d.comb += [cur_x.eq(xs), cur_y.eq(ys), cur_slot.eq(yslot),
                                     cur_ok.eq(synced & (xs < w) & (ys < h))]
                    m.d.comb += self.interior.eq(cur_ok & (cur_x >= b) & (cur_x <= w - 1 - b)
                                                 & (cur_y >= b + L) & (cur_y <= h - 1 - b + L))
                    m.d.comb += [wp.addr.eq(bases[o][cur_slot] + cur_x), wp.data.eq(word.data),
                                 wp.en.eq(self.write & cur_ok),
                                 pwp.addr.eq(bases[o][cur_slot] + cur_x), pwp.data.eq(pre_in),
                                 pwp.en.eq(self.write & cur_ok)]
                    # Read ahead: the stored scale test of the centre of this octave's *next* word,
                    # (x+1, y - L), into pre_next[o] one cycle later, so that Kp decides from a register,
                    # never from a memory's read data. (After a row's last word the next word, (0, y+1),
                    # is a border word, which never reads it.)
                    m.d.comb += prp.addr.eq(bases[o][self.slot] + cur_x + 1)
                    with m.If(self.write & cur_ok):
                        m.d.sync += synced.eq(1)
                        with m.If(word.eol):
                            m.d.sync += [xs.eq(0), ys.eq(Mux(cur_y < h, cur_y + 1, h)),
                                         yslot.eq(Mux(cur_slot == R - 1, 0, cur_slot + 1))]
                        with m.Else():
                            # cur_y / cur_slot: a ``first`` word restarts the row count as well.
                            m.d.sync += [xs.eq(Mux(cur_x < w, cur_x + 1, w)), ys.eq(cur_y), yslot.eq(cur_slot)]
        return pre_next

    def _window(self, m, bases, rd_addr, rdata):
        """The window load: step ``k`` (0..8) reads pixel k of the 3x3 block, step k+1 captures it."""
        R = self.rows
        ld_k = Signal(range(LOAD_STEPS + 1))
        ld_dy = Signal(range(3))
        ld_dx = Signal(range(3))
        with m.Switch(ld_k):
            for k in range(LOAD_STEPS):
                with m.Case(k):
                    m.d.comb += [ld_dy.eq(k // 3), ld_dx.eq(k % 3)]
        pslot = self.win_slot
        m.d.comb += [self.slot_up.eq(Mux(pslot == 0, R - 1, pslot - 1)),
                     self.slot_down.eq(Mux(pslot == R - 1, 0, pslot + 1))]
        ld_slot = Signal(range(R))
        m.d.comb += ld_slot.eq(Array([self.slot_up, pslot, self.slot_down])[ld_dy])
        ld_col = Signal(range(max(w for w, _ in self.sizes) + 2))
        m.d.comb += ld_col.eq(self.win_x + ld_dx - 1)
        for o in range(len(self.sizes)):
            m.d.comb += rd_addr[o].eq(bases[o][ld_slot] + ld_col)
        with m.If(self.load):
            m.d.sync += ld_k.eq(0)
        with m.Elif(self.step):
            m.d.sync += ld_k.eq(ld_k + 1)
            with m.Switch(ld_k):
                for k in range(1, LOAD_STEPS + 1):
                    with m.Case(k):
                        m.d.sync += self.window[k - 1].eq(rdata)
        m.d.comb += self.loaded.eq(ld_k == LOAD_STEPS)
