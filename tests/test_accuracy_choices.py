"""The accuracy choices of the default configuration, in the golden model (the RTL's bit-exactness is in
test_hdl_dog.py / test_hdl_kp.py / test_system.py): thresholds in grey levels, the 0.75 move threshold,
12-bit rows and a DoG rounded once from the fine Gaussians, Lowe's extra orientations."""

import numpy as np
import pytest

from golden import dog as gdog
from golden import kp as gkp
from golden.config import DEFAULT, ConfigError, SiftConfig, preset
from golden.descriptor import DEFAULT_PARAMS, DescriptorParams, descriptors, dominant_orientation, orientations
from golden.pipeline import run
from hdl.layouts import feature_layout
from sim.io import bundled


def test_thresholds_in_grey_levels():
    """Every DoG format means the same threshold: grey levels converted to LSBs in the config."""
    assert (DEFAULT.contrast_threshold, DEFAULT.extremum_threshold) == (1.5, 0.5)
    assert DEFAULT.dog_frac_bits == 3
    assert DEFAULT.contrast_threshold_fx == 12 * 256 and DEFAULT.extremum_threshold_lsb == 4
    half = DEFAULT.replace(dog_frac_bits=1)
    assert half.contrast_threshold_fx == 3 * 256 and half.extremum_threshold_lsb == 1
    assert DEFAULT.replace(extremum_threshold=0.6).extremum_threshold_lsb == 5       # ceil(4.8)
    paper = DEFAULT.replace(**preset("paper"))
    assert paper.contrast_threshold_fx == 384 and paper.extremum_threshold_lsb == 0
    for bad in ({"contrast_threshold": -1.0}, {"extremum_threshold": "x"}, {"refine_margin": 128},
                {"refine_margin": 1.5}, {"row_frac_bits": 9}, {"dog_round_bits": -1}):
        with pytest.raises(ConfigError):
            SiftConfig(**bad)


def _plateau_stack(v=20):
    """A DoG stack (5, 15, 16) whose only maximum is a 2-pixel plateau along x at scale 2: the
    refinement's offset is exactly +-0.5 in x at both points."""
    yy, xx = np.mgrid[0:15, 0:16]
    base = np.maximum(0, v - 3 * np.abs(yy - 7) - 3 * np.maximum(np.abs(xx - 7.5) - 0.5, 0)).astype(np.int16)
    return np.stack([base // 2, base * 3 // 4, base, base * 3 // 4, base // 2]).astype(np.int16)


def test_refine_margin_stops_the_ping_pong():
    """With the paper's 0.5 a point whose offset is exactly +-0.5 moves back and forth until "more than
    three moves" rejects it; with a margin it is kept there."""
    d = _plateau_stack()
    cfg = DEFAULT.replace(contrast_threshold=0.0, edge_r=1000, refine_margin=0)
    s, y, x = gkp.candidates(d, cfg)
    assert len(s) == 1
    f0, reason0, _ = gkp.refine(d, s, y, x, cfg)
    assert len(f0) == 0 and gkp.REASONS[reason0[0]] == "moves"
    for margin in (1, 64):
        f1, _, solves = gkp.refine(d, s, y, x, cfg.replace(refine_margin=margin))
        assert len(f1) == 1 and abs(int(f1["off_x"][0])) == 128 and solves[0] == 1    # kept at exactly 0.5


def test_refine_margin_bounds_offsets():
    """Every kept offset is below the move threshold T (192 by default) and fits the feature layout."""
    fr = run(bundled("coffee"), DEFAULT)
    off = np.abs(np.stack([fr.features[k] for k in ("off_x", "off_y", "off_s")]))
    assert off.max() < DEFAULT.refine_threshold_fx == 192 and off.max() >= 128     # offsets beyond 0.5 occur
    assert feature_layout(DEFAULT)["off_x"].shape.width == 9


def test_wide_rows_and_round_once_approach_a_float_cascade():
    """12-bit rows and a DoG rounded once from 15-bit fine Gaussians are closer to a float cascade's DoG
    (same kernels) than the 8-bit rows' DoG; with every width at 0 the passes are the paper's."""
    img = bundled("coffee")
    k = DEFAULT.kernels[0][0]
    assert np.array_equal(gdog.gauss_pass(img, k, DEFAULT, axis=1, in_frac=0), gdog.gauss_pass(img, k, DEFAULT, axis=1))
    narrow = DEFAULT.replace(row_frac_bits=0, dog_round_bits=0)
    fl = _float_dog0(img, DEFAULT)
    e_narrow = np.abs(gdog.pyramid(img, narrow)[1][0].astype(float) - fl)[:, 8:-8, 8:-8].mean()
    e_wide = np.abs(gdog.pyramid(img, DEFAULT)[1][0].astype(float) - fl)[:, 8:-8, 8:-8].mean()
    assert e_wide < 0.75 * e_narrow, (e_wide, e_narrow)
    # the Gaussian pixels stay 8 bits whatever the row width (the paper's fact)
    g, _ = gdog.pyramid(img, DEFAULT)
    assert all(x.dtype == np.uint8 for x in g)


def _float_dog0(img, cfg):
    """Octave 0's DoG of a float cascade with the same (normalised) kernels, in DoG LSBs."""
    from scipy.ndimage import correlate1d  # local: scipy is not a declared dependency (scikit-image's)
    cur, g = img.astype(float), []
    for k in cfg.kernels[0]:
        kk = np.asarray(k, float) / sum(k)
        cur = correlate1d(correlate1d(cur, kk, axis=1, mode="nearest"), kk, axis=0, mode="nearest")
        g.append(cur)
    g = np.stack(g)
    return (g[1:] - g[:-1]) * (1 << cfg.dog_frac_bits)


def test_dog_round_once():
    """D = (F(s+1) - F(s) + 2**(k-1)) >> k: floor shift of the exact difference, then the clip."""
    cfg = DEFAULT.replace(dog_round_bits=2, dog_signed=True, dog_bits=9)
    f = np.array([[[0, 5, 6, 7, 100]], [[1, 2, 13, 7, 0]]], dtype=np.int64)          # (2 scales, 1, 5)
    assert gdog.dog(f, cfg).tolist() == [[[0, -1, 2, 0, -25]]]


def test_extra_orientations():
    img = bundled("coffee")
    fr = run(img, DEFAULT)
    th0, _ = dominant_orientation(fr.orimag, fr.features, DEFAULT, DEFAULT_PARAMS)
    one = DescriptorParams(ori_peaks=0.0)
    idx, th = orientations(fr.orimag, fr.features, DEFAULT, one)
    assert np.array_equal(idx, np.arange(len(fr.features))) and np.array_equal(th, th0)
    idx2, th2 = orientations(fr.orimag, fr.features, DEFAULT, DEFAULT_PARAMS)       # default: Lowe's 0.8
    n = len(fr.features)
    assert DEFAULT_PARAMS.ori_peaks == 0.8
    assert len(idx2) > n and np.array_equal(idx2[:n], np.arange(n)) and np.allclose(th2[:n], th0)
    extra = idx2[n:]
    assert np.all(np.diff(extra) >= 0)
    # another strict local peak is >= 2 bins away; each parabolic offset is within half a bin
    assert np.all(np.abs(np.angle(np.exp(1j * (th2[n:] - th0[extra])))) >= np.radians(10) - 1e-9)
    # descriptors(): one per orientation, in the same order
    i3, t3, d3 = descriptors(fr.orimag, fr.features, DEFAULT, DEFAULT_PARAMS)
    assert np.array_equal(i3, idx2) and np.allclose(t3, th2) and d3.shape == (len(idx2), 128)
