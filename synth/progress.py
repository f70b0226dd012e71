"""Progress of a long synthesis: a bar over the blocks, with the running block's name and how long it
has been running, refreshed while one Yosys (or nextpnr) run takes minutes without a word.

:func:`synth.estimate.estimate` calls the object with each block's name when the block starts and
:meth:`BlockProgress.stage` when it moves on to another tool (nextpnr for the Fmax proxy).
"""

from __future__ import annotations

import sys
import threading
import time

__all__ = ["BlockProgress", "fmt_elapsed"]


def fmt_elapsed(seconds: float) -> str:
    """``12 s``, ``3 min 05 s``, ``1 h 02 min``."""
    s = int(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class BlockProgress:
    """A context manager and the ``progress`` callback of :func:`synth.estimate.estimate`.

    ``blocks``: the names, in the order they will run. On a terminal a tqdm bar, its postfix the
    running block, its tool and its elapsed time, refreshed every ``tick`` seconds (default 1); into a
    log (not a terminal) plain lines instead: one as each block starts, one every ``tick`` seconds
    (default 60) while it runs. Each finished block gets one line with its time."""

    def __init__(self, blocks, *, desc="synth", file=None, disable=False, tick=None):
        # heavy: kept off `siftrtl --help` (the CLI imports this module): tqdm, ~20 ms
        from tqdm import tqdm

        self.file = sys.stderr if file is None else file
        self.tty = bool(getattr(self.file, "isatty", lambda: False)())
        self.tick = tick if tick is not None else (1.0 if self.tty else 60.0)
        self.desc, self.total, self.done, self.quiet = desc, len(list(blocks)), 0, disable
        # tqdm's remaining-time guess is left out: the blocks differ in size by a factor of 100.
        self.bar = tqdm(total=self.total, desc=desc, unit="block", file=self.file,
                        disable=disable or not self.tty, dynamic_ncols=True,
                        bar_format="{desc}: {n_fmt}/{total_fmt} blocks |{bar}| {elapsed} elapsed{postfix}")
        self._lock = threading.Lock()
        self._block = None
        self._stage = ""
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread = None

    # -- the callback
    def __call__(self, block: str) -> None:
        with self._lock:
            self._finish_current()
            self._block, self._stage, self._t0 = block, "yosys", time.monotonic()
            self._line(f"{self.desc} {self.done + 1}/{self.total}: {block} ...")
            self._show()

    def stage(self, name: str) -> None:
        with self._lock:
            self._stage = name
            self._line(f"  {self._block}: {name} ...")
            self._show()

    # -- internals (called with the lock held)
    def _line(self, text: str) -> None:
        """A line into the log (nothing on a terminal, where the bar says it)."""
        if not self.quiet and not self.tty:
            print(text, file=self.file, flush=True)

    def _show(self, tick=False) -> None:
        if self._block is None:
            return
        running = f"{self._block}: {self._stage} {fmt_elapsed(time.monotonic() - self._t0)}"
        if self.tty:
            self.bar.set_postfix_str(running, refresh=True)
        elif tick:
            self._line(f"  {running}, still running")

    def _finish_current(self) -> None:
        if self._block is None:
            return
        line = f"  {self._block}: done in {fmt_elapsed(time.monotonic() - self._t0)}"
        if self.tty and not self.quiet:
            self.bar.write(line, file=self.file)
        self._line(line)
        self.bar.update(1)
        self.done += 1
        self._block = None

    def _run(self) -> None:
        while not self._stop.wait(self.tick):
            with self._lock:
                self._show(tick=True)

    # -- context manager
    def __enter__(self):
        if not self.quiet:
            self._thread = threading.Thread(target=self._run, name="synth-progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            if exc_type is None:
                self._finish_current()
        self.bar.close()
        return False
