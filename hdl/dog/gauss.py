"""Separable 7x7 Gaussian filter module of the DoG block (IV-C1, Fig. 4).

One :class:`GaussianFilter` is one of the paper's 18 dedicated Gaussian modules: a row pass over a
7-pixel shift register, then a column pass over 6 line buffers, one pixel per clock, bit-exact with
``golden.dog.gaussian``.

Architecture
------------
The whole filter is one lock-step pipeline: every register (and both ports of every line buffer)
updates only on ``adv``, the cycle in which the pipeline takes one *step*. A step consumes one
input pixel, or, after the frame's last pixel, one internal flush position (``i.ready`` low), and
loads the output register. Because nothing moves without ``adv``, input gaps and output stalls
cannot change what is computed, only when.

::

    i ─► sr[0..6] ─► R1 products ─► R2 sum ─► R3 ×mult ─► C0 row-pass pixel ─► C1 products ─► C2 sum ─► C3 ×mult ─► o
         (row window)                                      + lb0..lb5 reads    (column window)

* Row pass: the window's newest pixel is position ``p``; its centre is ``p-3``. The window fits in
  one row iff the newest pixel's column is >= 6; elsewhere (first and last 3 columns, golden
  ``gauss_pass``) the centre tap is passed unchanged. The window is allowed to straddle two rows:
  the positions that do are exactly the border ones, so no row-end flush is needed.
* Column pass: the row-pass pixel ``q`` and ``lb0..lb5[x]`` (rows ``y-1 .. y-6``, read one step
  ahead through synchronous read ports) form the column window; ``lbk[x]`` is rewritten with
  ``lb(k-1)[x]`` in the same step, so the 6 memories form a 6-row delay chain. The window fits iff
  its newest row is 6..h-1; elsewhere the centre (``lb2``) is passed. Rows of a previous frame or of
  the flush are only ever read into border windows, whose result is the centre alone: no state
  leaks between frames and the memories need no clearing.
* Multiplier-saving structure (Fig. 4): the symmetric taps are pre-added (``x0+x6``, ``x1+x5``,
  ``x2+x4``) so each pass has one product per *distinct* tap; a tap of 0 costs nothing and a tap
  of 1 only its pre-adder. With the config's kernels (end taps 0/1, e.g. ``1 14 68 115 68 14 1``)
  that is at most 3 coefficient multipliers per pass, 6 per filter, against 14 for a plain separable
  7+7 filter. The paper saves 6 of 14 (2 by reusing symmetric products, 4 by end taps of 1/0),
  keeping 8; pre-adding every symmetric pair saves 8 of 14. Each pass also has one constant
  multiplier for the ÷N normalisation ``(acc*mult + 2**(shift-1)) >> shift`` (clamped to 255), with
  ``(mult, shift) = cfg.norm(kernel)``; the paper does not say how it divides by N. Inner taps of 1
  (e.g. ``0 1 40 144 40 1 0``) also need no multiplier: :attr:`GaussianFilter.multipliers` counts
  the coefficient multipliers a given kernel really needs.
* No DSP block: every product has a constant operand, so each is shifts and adds
  (:func:`hdl.arith.const_mul`, the constant's canonical signed digits), registered as a multiplier
  output would be. The DSP blocks are left to the products of two variables (Kp, the descriptor engine).
* Wider rows (``row_frac = r > 0``): the row pass rounds its normalising product to ``8 + r`` bits
  (units ``2**-r``), and the line buffers and the column pass carry those; the column pass's result
  is still rounded to the 8-bit Gaussian pixel. Only the half-filtered rows inside the filter are
  wider; the pixel that leaves it is 8 bits (golden ``gauss_pass(..., in_frac=r)``).
* Fine output (``fine = f > 0``): the column pass's normalising product is rounded a second time,
  to ``8 + f`` bits (one adder and a clamp at ``255 * 2**f``, no multiplier). It leaves in the
  payload's ``fine`` member beside the 8-bit pixel, for the DoG subtractors (``hdl.dog``). Where a
  window does not fit, each result is the centre tap converted to its fraction bits (shifted up, or
  rounded ``(v + 2**(d-1)) >> d``).
* Registered multiplier outputs (R1/C1 and R3/C3) and synchronous (registered) memory read ports,
  as Stratix II M4K blocks need. Memory: 6 line buffers of ``w`` x ``8 + row_frac`` bits, plus
  ``3*w`` x the sideband width; at 320 wide: 23,040 bits with the default 12-bit rows (``row_frac_bits``
  4), 15,360 with the paper's 8-bit rows (one 512x8 M4K block per line buffer). A
  kernel with end taps 0 (``0 1 40 144 40 1 0``) never multiplies row y-6, so it gets 5 line
  buffers, and ``0 0 2 13 2 0 0`` gets 4: the "0 costs nothing" of IV-C1 applied to memory too.

Sideband
--------
With ``sideband=<shape>`` the input payload has an extra ``side`` member that leaves together with
the output pixel of the *same* (x, y) (the centre tap), i.e. delayed by exactly the filter's lag.
It rides a 4-deep shift register beside ``sr``, the row-pass pipeline, then the first 3 line buffers
(widened by its width, ``3*w*bits`` memory bits: the least a 3-row delay can cost) and the column
pass pipeline. The DoG block uses it to align G(s) with G(s+1) and to carry the DoG values already
computed down the cascade (Fig. 6) without separate delay lines.

Timing (``w`` x ``h`` frame)
----------------------------
* Lag ``L = 3*w + 11`` steps: 3 columns + 3 rows of window centre, 8 pipeline registers.
  Dense input, ready output: pixel (x, y) leaves ``L + 1 = 3*w + 12`` cycles after it entered.
* ``flush_pace`` (constructor, default 1) paces the flush: one flush step per ``flush_pace`` cycles,
  counted from the cycle the flush begins (the DoG block flushes octave ``o`` at one step per ``2**o``
  cycles, :attr:`golden.config.SiftConfig.dog_flush_pace`, so that each octave's last rows reach Kp at
  that octave's own rate during the camera's vertical blanking). The timing below is for 1; with
  ``p``, the last output leaves ``(lag - 1) * p + 2`` cycles after the last input.
* A frame takes ``w*h`` input steps then ``L`` flush steps (``i.ready`` low), so the period of
  back-to-back frames is ``cycles_per_frame = w*h + 3*w + 11`` cycles; counting the first input
  transfer as cycle 0, the last output transfers in cycle ``w*h + L`` and the next frame's first
  pixel can be taken in that same cycle. The paper's camera-rate clock must therefore be at least
  ``(w*h + L) * fps`` (0.4 % above ``w*h*fps`` at 320x240), or the camera must blank that long.
* Throughput 1 pixel per cycle. The output port register has a skid register behind it and the
  pipeline steps only while the skid is empty, so ``i.ready`` is a function of registers alone (not
  of ``o.ready``): the 18 cascaded filters' ready paths do not chain combinationally, and a stall
  costs no throughput when ready returns (the skid drains into the port register first).

Framing: the filter counts positions itself (``width`` x ``height`` from the constructor); of the
input markers only ``first`` is used. After reset, and after each flushed frame, it drops pixels until
a ``first``. A ``first`` in the middle of a frame restarts the frame: the outputs whose 7x7 window was
complete (pixel ``c`` of a frame cut after ``n`` pixels, ``c <= n - 3*w - 4``) still come out, correct,
with their old markers; the others are dropped; then the new frame follows.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Mux, Signal, Value, unsigned
from amaranth.lib import data, enum, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from ..arith import const_mul
from ..layouts import pixel_layout

__all__ = ["GaussianFilter", "gauss_layout", "check_kernel"]

TAPS = 7
RADIUS = TAPS // 2
PIPE_STAGES = 8            #: registers between the window and the output (see module docstring)


def gauss_layout(sideband=None, fine: int = 0) -> data.StructLayout:
    """Payload of a Gaussian filter stream: :func:`pixel_layout` plus an optional ``side`` member and,
    with ``fine > 0``, a ``fine`` member (the column pass rounded to ``8 + fine`` bits)."""
    if sideband is None and not fine:
        return pixel_layout(unsigned(8))
    members = {"data": unsigned(8), "first": 1, "eol": 1, "last": 1}
    if sideband is not None:
        members["side"] = sideband
    if fine:
        members["fine"] = unsigned(8 + fine)
    return data.StructLayout(members)


def check_kernel(kernel, coef_max: int = 255) -> tuple:
    """Validate a kernel for the Fig. 4 structure; returns it as a tuple of ints or raises ValueError."""
    try:
        k = tuple(kernel)
    except TypeError:
        raise ValueError(f"kernel must be a sequence of {TAPS} integers, got {kernel!r}") from None
    if len(k) != TAPS:
        raise ValueError(f"kernel must have {TAPS} taps (the paper's 7x7 separable filter), got {len(k)}: {k}")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in k):
        raise ValueError(f"kernel taps must be integers, got {k}")
    if any(v < 0 or v > coef_max for v in k):
        raise ValueError(f"kernel taps must be in 0..{coef_max} (8-bit multiplier operands), got {k}")
    if k != k[::-1]:
        raise ValueError(f"kernel must be symmetric (taps are pre-added in pairs, Fig. 4), got {k}")
    if k[0] > 1:
        raise ValueError(f"kernel end taps must be 0 or 1 (they have no multiplier, IV-C1), got {k}")
    if sum(k) == 0:
        raise ValueError(f"kernel must not be all zeros, got {k}")
    return k


class _Phase(enum.Enum, shape=2):
    IDLE = 0       # waiting for a `first` (after reset or after a flushed frame)
    RUN = 1        # taking input pixels
    FLUSH = 2      # input done: stepping internal positions until the last output is loaded


class GaussianFilter(wiring.Component):
    """One 7x7 separable Gaussian module (IV-C1, Fig. 4); bit-exact with ``golden.dog.gaussian``.

    Parameters: ``cfg`` (a :class:`golden.config.SiftConfig`, for ``norm``/``coef_max``), ``kernel``
    (7 symmetric ints, end taps 0/1), ``width`` x ``height`` of the frames (each >= 7), an
    optional ``sideband`` shape carried from each input pixel to the output pixel of the same (x, y),
    ``fine``: with ``fine > 0`` the output also carries the column pass rounded to ``8 + fine`` bits
    (golden ``gaussian_fine``; the DoG subtractors use it), and ``row_frac``: the row pass's result and
    the line buffers are ``8 + row_frac`` bits. Both default to the config's (``dog_frac_bits +
    dog_round_bits``, ``row_frac_bits``): the filter is then golden ``gaussian_fine(img, kernel, cfg)``.

    Ports: ``i: In(stream.Signature(gauss_layout(sideband)))``, ``o: Out(stream.Signature(
    gauss_layout(sideband, fine)))``.

    Attributes: ``lag`` (= ``3*width + 11`` steps), ``latency`` (``lag + 1`` cycles, pixel in to
    the same pixel out at full rate), ``cycles_per_frame`` (``width*height + lag``),
    ``multipliers`` (coefficient multipliers of both passes; the two ÷N multipliers come on top),
    ``line_buffers`` (6, or fewer when the outer taps are 0), ``memory_bits`` (line buffers).
    """

    def __init__(self, cfg, kernel, width: int, height: int, *, sideband=None, fine: int | None = None,
                 row_frac: int | None = None, flush_pace: int = 1):
        self.kernel = check_kernel(kernel, cfg.coef_max)
        if fine is None:
            fine = cfg.dog_frac_bits + cfg.dog_round_bits
        if row_frac is None:
            row_frac = cfg.row_frac_bits
        for name, v in (("fine", fine), ("row_frac", row_frac)):
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 16:
                raise ValueError(f"{name} must be an integer in 0..16, got {v!r}")
        for name, v in (("width", width), ("height", height)):
            if not isinstance(v, int) or isinstance(v, bool):
                raise ValueError(f"{name} must be an integer, got {v!r}")
            if v < TAPS:
                raise ValueError(f"{name} {v} is smaller than the {TAPS}-tap kernel: the filter needs "
                                 f"frames of at least {TAPS}x{TAPS}")
        if not isinstance(flush_pace, int) or flush_pace < 1:
            raise ValueError(f"flush_pace must be an integer >= 1, got {flush_pace!r}")
        self.flush_pace = flush_pace
        self.width, self.height = width, height
        self.sideband = sideband
        self.fine = fine
        self.row_frac = row_frac
        self.side_bits = 0 if sideband is None else Value.cast(Signal(sideband)).shape().width
        self.mult, self.shift = cfg.norm(self.kernel)
        self.lag = 3 * width + RADIUS + PIPE_STAGES
        self.latency = self.lag + 1
        self.cycles_per_frame = width * height + self.lag
        distinct = self.kernel[:RADIUS + 1]
        self.multipliers = 2 * sum(1 for v in distinct if v > 1)
        # Line buffers: rows y-1 .. y-6 of the column window, but a kernel whose outer taps are 0
        # (e.g. 0 0 2 13 2 0 0) never multiplies its outermost rows: those memories are left out.
        # The centre row (lb2, border pass-through and sideband) is always kept.
        zeros = next(j for j, v in enumerate(self.kernel) if v)
        self.line_buffers = max(RADIUS, TAPS - 1 - zeros)
        self.memory_bits = width * (self.line_buffers * (8 + row_frac) + RADIUS * self.side_bits)
        super().__init__({"i": In(stream.Signature(gauss_layout(sideband))),
                          "o": Out(stream.Signature(gauss_layout(sideband, fine))),
                          # will emit more without more input: flushing, or outputs not yet taken
                          # (simulation status; a frame cut short waits in RUN and is not busy)
                          "busy": Out(1)})

    # One pass's arithmetic (R1-R3 or C1-C3): products of the pre-added symmetric pairs, their sum,
    # the normalising product; all registered on `adv`. The window holds ``8 + in_frac``-bit values;
    # returns, combinational from the last register, one clamped result per entry of ``fracs``, the
    # product rounded to ``8 + f`` bits (``f`` fraction bits): one adder and a clamp each, no multiplier.
    def _pass(self, m, prefix, window, adv, in_frac, fracs):
        k = self.kernel
        terms = []
        for j in range(RADIUS + 1):
            if k[j] == 0:
                continue                      # a zero tap costs nothing
            if j < RADIUS:
                pair = Signal(unsigned(9 + in_frac), name=f"{prefix}_pair{j}")
                m.d.comb += pair.eq(window[j] + window[TAPS - 1 - j])
            else:
                pair = window[RADIUS]
            prod = Signal(unsigned(pair.shape().width + k[j].bit_length()), name=f"{prefix}_prod{j}")
            # A tap of 1 needs only the pre-adder; every other tap shifts and adds (registered).
            with m.If(adv):
                m.d.sync += prod.eq(const_mul(pair, k[j]))
            terms.append(prod)
        acc = Signal(unsigned(((255 << in_frac) * sum(k)).bit_length()), name=f"{prefix}_acc")
        total = terms[0]
        for t in terms[1:]:
            total = total + t
        with m.If(adv):
            m.d.sync += acc.eq(total)
        scaled = Signal(unsigned(acc.shape().width + self.mult.bit_length()), name=f"{prefix}_scaled")
        with m.If(adv):
            m.d.sync += scaled.eq(const_mul(acc, self.mult))
        out = []
        for f in fracs:
            sh = self.shift - f + in_frac
            rounded = Signal(unsigned(scaled.shape().width + 1), name=f"{prefix}_rounded{f}")
            m.d.comb += rounded.eq(scaled + (1 << (sh - 1)))
            quot = rounded[sh:]
            top = 255 << f
            res = Signal(unsigned(8 + f), name=f"{prefix}_res{f}")
            # Saturate on purpose: mult is round(2**shift / N), which overshoots 255 grey levels by a few
            # LSBs when the fractions are wide (test_filter_clamps_the_overshoot).
            m.d.comb += res.eq(Mux(quot > top, top, quot[:8 + f]))
            out.append(res)
        return out

    @staticmethod
    def _convert(value, in_frac: int, f: int):
        """A border pixel's centre tap (``in_frac`` fraction bits) at ``f`` fraction bits: shifted up,
        or rounded down, ``(v + 2**(d-1)) >> d``, as golden ``gauss_pass``."""
        if f >= in_frac:
            return value << (f - in_frac)
        d = in_frac - f
        return (value + (1 << (d - 1))) >> d

    @staticmethod
    def _delay(m, value, n, adv, name):
        """``value`` delayed by ``n`` pipeline steps."""
        cur = value
        for s in range(n):
            nxt = Signal(cur.shape(), name=f"{name}_d{s + 1}")
            with m.If(adv):
                m.d.sync += nxt.eq(cur)
            cur = nxt
        return cur

    def _steps(self, m, phase, skid_valid):
        """When the pipeline takes a step (``adv``), and the position of that step: ``i.ready``, the
        flush pacing and the (x, y) counters. Returns ``(adv, cur_x, cur_y)``."""
        w = self.width
        out_free = Signal()       # the step's output, if any, has a register to go to
        adv = Signal()
        start = Signal()          # this step takes a `first` pixel: position (0, 0)
        m.d.comb += [
            out_free.eq(~skid_valid),
            self.i.ready.eq(out_free & (phase != _Phase.FLUSH)),
            start.eq(self.i.valid & self.i.payload.first & (phase != _Phase.FLUSH)),
        ]
        # Flush pacing: a step in the first flush cycle, then one every flush_pace cycles.
        if self.flush_pace > 1:
            pace_cnt = Signal(range(self.flush_pace), name="flush_pace_cnt")
            flush_tick = pace_cnt == 0
            with m.If(phase == _Phase.FLUSH):
                m.d.sync += pace_cnt.eq(Mux(pace_cnt == self.flush_pace - 1, 0, pace_cnt + 1))
            with m.Else():
                m.d.sync += pace_cnt.eq(0)
        else:
            flush_tick = 1
        with m.Switch(phase):
            with m.Case(_Phase.IDLE):
                m.d.comb += adv.eq(out_free & start)     # other pixels are dropped (resync)
            with m.Case(_Phase.RUN):
                m.d.comb += adv.eq(out_free & self.i.valid)
            with m.Case(_Phase.FLUSH):
                m.d.comb += adv.eq(out_free & flush_tick)

        # Position (x, y) of the next step; y runs past h-1 during the flush (at most h+4).
        x = Signal(range(w))
        y = Signal(range(self.height + 6))
        cur_x = Signal.like(x)
        cur_y = Signal.like(y)
        m.d.comb += [cur_x.eq(Mux(start, 0, x)), cur_y.eq(Mux(start, 0, y))]
        with m.If(adv):
            with m.If(cur_x == w - 1):
                m.d.sync += [x.eq(0), y.eq(cur_y + 1)]
            with m.Else():
                m.d.sync += [x.eq(cur_x + 1), y.eq(cur_y)]
        return adv, cur_x, cur_y

    def _meta(self, m, cur_x, cur_y):
        """What the step at (cur_x, cur_y) means downstream (M0, aligned with the window): the row pass's
        centre is q = p - 3 (may be on the previous row); the output is c = q - 3w. Returns
        ``(layout, value)``."""
        w, h = self.width, self.height
        meta_layout = data.StructLayout({
            "row_ok": 1,                    # row window of p inside one row
            "xq": range(w),                 # column of q (line buffer address)
            "col_ok": 1,                    # column window of q inside the frame
            "emit": 1, "first": 1, "eol": 1, "last": 1,   # output c = q - 3w: exists / markers
        })
        wrap = cur_x < RADIUS
        xq = Mux(wrap, cur_x + (w - RADIUS), cur_x - RADIUS)
        yq1 = Mux(wrap, cur_y, cur_y + 1)     # row of q, plus 1 (q may be on row -1)
        meta_next = Signal(meta_layout)
        m.d.comb += [
            meta_next.row_ok.eq(cur_x >= TAPS - 1),
            meta_next.xq.eq(xq),
            meta_next.col_ok.eq((yq1 >= TAPS) & (yq1 <= h)),
            meta_next.emit.eq((yq1 >= RADIUS + 1) & (yq1 <= h + RADIUS)),
            meta_next.first.eq((xq == 0) & (yq1 == RADIUS + 1)),
            meta_next.eol.eq(xq == w - 1),
            meta_next.last.eq((xq == w - 1) & (yq1 == h + RADIUS)),
        ]
        return meta_layout, meta_next

    def _line_buffers(self, m, word, rd_addr, wr_addr, adv):
        """The 6-row delay chain (C0): ``lbk[x]`` is rewritten with ``lb(k-1)[x]`` (``lb0`` with ``word``,
        the row-pass pixel and its sideband) in the step that reads it. lb0..lb2 also hold the sideband:
        lb2[x] then holds the centre row's, i.e. that of c. Returns the read data of every line buffer."""
        rw = 8 + self.row_frac
        lb_rd = []
        prev_word = word
        for k in range(self.line_buffers):
            wide = self.side_bits if k < RADIUS else 0
            mem = Memory(shape=unsigned(rw + wide), depth=self.width, init=[])
            m.submodules[f"lb{k}"] = mem
            rd = mem.read_port(domain="sync")      # synchronous: a registered memory output
            wr = mem.write_port()
            m.d.comb += [
                rd.addr.eq(rd_addr), rd.en.eq(adv),     # read x_q one step ahead of C0
                wr.addr.eq(wr_addr), wr.en.eq(adv),
                wr.data.eq(prev_word[:rw + wide]),
            ]
            lb_rd.append(rd.data)
            prev_word = rd.data
        return lb_rd

    def _output(self, m, new, new_valid, skid, skid_valid):
        """Register O (the port) plus a skid register S. The pipeline stops only when S is full, a
        registered condition: i.ready does not depend on o.ready, so the ready paths of the 18 cascaded
        filters do not chain combinationally."""
        with m.If(self.o.valid & self.o.ready):
            with m.If(skid_valid):
                m.d.sync += [self.o.payload.eq(skid), skid_valid.eq(0)]     # (adv is low: S was full)
            with m.Else():
                m.d.sync += [self.o.payload.eq(new), self.o.valid.eq(new_valid)]
        with m.Elif(new_valid):
            with m.If(self.o.valid):
                m.d.sync += [skid.eq(new), skid_valid.eq(1)]
            with m.Else():
                m.d.sync += [self.o.payload.eq(new), self.o.valid.eq(1)]

    def elaborate(self, platform):
        m = Module()
        w, h = self.width, self.height
        sbw = self.side_bits
        i_payload = self.i.payload

        phase = Signal(_Phase)
        skid = Signal(self.o.payload.shape())
        skid_valid = Signal()
        adv, cur_x, cur_y = self._steps(m, phase, skid_valid)

        taking = Signal()
        m.d.comb += taking.eq(phase != _Phase.FLUSH)
        pix = Signal(unsigned(8))
        side_in = Signal(sbw)
        # Flush steps feed zeros: they only ever reach border windows (centre-only results).
        m.d.comb += pix.eq(Mux(taking, i_payload.data, 0))
        if sbw:
            m.d.comb += side_in.eq(Mux(taking, Value.cast(i_payload.side), 0))
        meta_layout, meta_next = self._meta(m, cur_x, cur_y)

        # --- row window: 7-pixel shift register, sideband beside its first 4 taps ---
        sr = [Signal(unsigned(8), name=f"sr{j}") for j in range(TAPS)]
        meta0 = Signal(meta_layout)
        with m.If(adv):
            m.d.sync += [sr[0].eq(pix), meta0.eq(meta_next)]
            m.d.sync += [sr[j].eq(sr[j - 1]) for j in range(1, TAPS)]
        if sbw:
            sbq = [Signal(sbw, name=f"sbq{j}") for j in range(RADIUS + 1)]
            with m.If(adv):
                m.d.sync += sbq[0].eq(side_in)
                m.d.sync += [sbq[j].eq(sbq[j - 1]) for j in range(1, RADIUS + 1)]
            side_q = sbq[RADIUS]         # sideband of q, the row window's centre

        # --- row pass R1..R3 ---
        rf = self.row_frac
        rw = 8 + rf                      # row-pass pixel width (the line buffers' data)
        row_res, = self._pass(m, "row", sr, adv, 0, (rf,))
        row_centre = self._delay(m, sr[RADIUS], 3, adv, "row_centre")
        meta3 = self._delay(m, meta0, 3, adv, "meta_row")
        rp_next = Signal(unsigned(rw))
        m.d.comb += rp_next.eq(Mux(meta3.row_ok, row_res, row_centre << rf))
        if sbw:
            side3 = self._delay(m, side_q, 3, adv, "side_row")

        # --- C0: row-pass pixel q, and the line buffers' column x_q (read on the same step) ---
        rp = Signal(unsigned(rw))
        meta_c0 = Signal(meta_layout)
        with m.If(adv):
            m.d.sync += [rp.eq(rp_next), meta_c0.eq(meta3)]
        if sbw:
            side_c0 = Signal(sbw)
            with m.If(adv):
                m.d.sync += side_c0.eq(side3)
        lb_rd = self._line_buffers(m, Cat(rp, side_c0) if sbw else rp, meta3.xq, meta_c0.xq, adv)

        # --- column pass C1..C3: rows y_q, y_q-1, ..., y_q-6; rows without a line buffer have a zero
        # tap and are never read.
        col_window = [rp] + [d[:rw] for d in lb_rd] + [None] * (TAPS - 1 - self.line_buffers)
        col_res, *col_fine = self._pass(m, "col", col_window, adv, rf, (0, self.fine) if self.fine else (0,))
        col_centre = self._delay(m, col_window[RADIUS], 3, adv, "col_centre")
        meta7 = self._delay(m, meta_c0, 3, adv, "meta_col")
        if sbw:
            side7 = self._delay(m, lb_rd[RADIUS - 1][rw:], 3, adv, "side_col")

        # --- output ---
        new = Signal(self.o.payload.shape())
        m.d.comb += [
            new.data.eq(Mux(meta7.col_ok, col_res, self._convert(col_centre, rf, 0))),
            new.first.eq(meta7.first),
            new.eol.eq(meta7.eol),
            new.last.eq(meta7.last),
        ]
        if self.fine:
            m.d.comb += new.fine.eq(Mux(meta7.col_ok, col_fine[0], self._convert(col_centre, rf, self.fine)))
        if sbw:
            m.d.comb += new.side.eq(side7)
        self._output(m, new, adv & meta7.emit, skid, skid_valid)

        # --- phase ---
        with m.If(adv):
            with m.Switch(phase):
                with m.Case(_Phase.IDLE):
                    m.d.sync += phase.eq(_Phase.RUN)
                with m.Case(_Phase.RUN):
                    with m.If((cur_x == w - 1) & (cur_y == h - 1)):
                        m.d.sync += phase.eq(_Phase.FLUSH)
                    # (a `first` here restarts the frame: cur_x/cur_y already are 0, 0)
                with m.Case(_Phase.FLUSH):
                    with m.If(meta7.emit & meta7.last):
                        m.d.sync += phase.eq(_Phase.IDLE)
        m.d.comb += self.busy.eq((phase == _Phase.FLUSH) | self.o.valid | skid_valid)
        return m
