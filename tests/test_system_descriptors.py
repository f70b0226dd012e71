"""The feature camera: SiftTop with the on-chip descriptor engine, whole 320x240 frames under Verilator.

Every frame's descriptors must equal :func:`golden.descriptor_int.descriptor_records` of golden's features
and OriMag images byte for byte (``sim.system.compare``), and nothing may be dropped anywhere: not by
the camera interface, not by the DoG->Kp FIFOs, not by the engine's queues or its window.
"""

from __future__ import annotations

import numpy as np
import pytest

from golden.config import DEFAULT
from sim.io import dense_texture
from sim.system import compare, golden_frames, intact, run_frames, saturated

from .conftest import PHOTOS, needs_verilator, photo


def _run(frames, cfg=DEFAULT):
    needs_verilator()
    run = run_frames(frames, cfg, backend="verilator", descriptors=True)
    assert run.stop_reason == "done"
    checks = compare(run, golden_frames(frames, cfg, run))
    return run, checks


def _nothing_lost(run):
    st = run.desc_status
    assert st["dropped_full"] == st["dropped_late"] == st["overflow"] == st["late"] == 0, st
    assert sum(run.camera_lost) == 0 and not run.camera_overrun
    assert not any(run.fifo_overflow)
    # every feature has every descriptor, and each counter agrees with the frames' counts
    assert run.desc_lost == [0] * run.n_frames and saturated(run) == []
    assert all(intact(run, k) for k in range(run.n_frames))


def test_photographs_every_descriptor_exact():
    """The five bundled photographs one after the other in one run (state carried across frames)."""
    frames = [photo(n, (DEFAULT.width, DEFAULT.height)) for n in PHOTOS]
    run, checks = _run(frames)
    for k, c in enumerate(checks):
        assert c["descriptors"] and c["matches_golden"], (PHOTOS[k], c["detail"])
    _nothing_lost(run)
    n = [len(d) for d in run.descriptors]
    assert min(n) > 300 and run.desc_status["descriptors"] == sum(n)
    assert any((d["rank"] > 0).any() for d in run.descriptors)      # extra orientations occur


@pytest.fixture(scope="module")
def dense_run():
    frames = [dense_texture(DEFAULT.width, DEFAULT.height, seed=s) for s in (1, 2)]
    return _run(frames)


def test_dense_frames_exact_and_nothing_dropped(dense_run):
    """Two dense frames (at least 1,500 features each) at 30 frames/s: exact, and nothing dropped."""
    run, checks = dense_run
    for c in checks:
        assert c["descriptors"] and c["matches_golden"], c["detail"]
    assert min(len(f) for f in run.features) >= 1500
    _nothing_lost(run)


def test_dense_frames_sustain_45000_descriptors_per_second(dense_run):
    """The throughput goal: at the configured clocks (every one at most 100 MHz) the camera runs at
    30 frames/s and every descriptor of the dense frames comes out, at least 45,000 per second."""
    run, _ = dense_run
    assert max(DEFAULT.clocks.values()) <= 100e6
    assert run.fps == pytest.approx(30.0, rel=1e-3)
    per_s = np.mean([len(d) for d in run.descriptors]) * run.fps
    assert per_s >= 45_000, per_s
