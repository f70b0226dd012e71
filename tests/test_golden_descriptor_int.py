"""golden.descriptor_int: the integer (fixed-point) golden descriptor against the float reference, its
arithmetic primitives, and a plain re-implementation of its specification."""

import dataclasses
import math

import numpy as np
import pytest

import golden.descriptor_int as di
from golden import DEFAULT as cfg
from golden.descriptor import DescriptorParams, describe, descriptors, dominant_orientation, orientations
from golden.features import empty_features
from golden.pipeline import run
from sim.cli.options import parse_key_values
from sim.experiments.evaluate import load_image

PF = DescriptorParams()
PI = DescriptorParams(arithmetic="int")


@pytest.fixture(scope="module", params=["camera", "coins"])
def frame(request):
    return run(load_image(request.param), cfg)


def _deg(a, b):
    return np.abs((np.degrees(a) - np.degrees(b) + 180.0) % 360.0 - 180.0)


# ---------------------------------------------------------------- (a) agreement with the float reference
def test_orientation_agrees_with_float(frame):
    """Dominant orientation, integer vs float, same features. Bound: >= 99.0 % within 1 degree and
    >= 99.5 % within one OriMag bin (10 degrees) (measured on the six photographs: 99.78-100 % within
    1 degree, 99.78-100 % within 10; the rest are argmax flips between two near-equal peaks)."""
    f = frame.features
    tf, _ = dominant_orientation(frame.orimag, f, cfg, PF)
    ti, hist = di.dominant_orientation(frame.orimag, f, cfg, PI)
    assert ti.dtype == np.int64 and hist.dtype == np.int64 and np.all((ti >= 0) & (ti < 1 << 16))
    err = _deg(tf, di.angle_to_rad(ti))
    assert np.mean(err <= 1.0) >= 0.990, np.mean(err <= 1.0)
    assert np.mean(err <= 10.0) >= 0.995, np.mean(err <= 10.0)


def test_descriptor_bytes_agree_with_float(frame):
    """Descriptors at the same orientation (the float's, as a 16-bit angle), integer vs float. Bound:
    >= 99.0 % of bytes within 1 level, >= 99.7 % within 4, and >= 99.5 % of integer descriptors have
    their float counterpart as nearest neighbour among the frame's float descriptors (measured on the
    six photographs: 99.18-99.34 %, 99.88-99.91 %, 99.9-100 %; the larger differences are samples whose
    nearest-pixel orientation code flips at a pixel boundary, which RootSIFT amplifies)."""
    f = frame.features
    tf, _ = dominant_orientation(frame.orimag, f, cfg, PF)
    th16 = np.round(tf / (2 * math.pi) * 65536).astype(np.int64) & 0xFFFF
    _, di_ = di.describe(frame.orimag, f, cfg, PI, theta=th16)
    _, df = describe(frame.orimag, f, cfg, PF, angles=di.angle_to_rad(th16))
    e = np.abs(di_.astype(int) - df.astype(int))
    assert np.mean(e <= 1) >= 0.990, np.mean(e <= 1)
    assert np.mean(e <= 4) >= 0.997, np.mean(e <= 4)
    dd = ((di_[:, None, :].astype(np.int32) - df[None].astype(np.int32)) ** 2).sum(-1)
    assert np.mean(dd.argmin(axis=1) == np.arange(len(f))) >= 0.995


def test_extra_orientations_agree_with_float(frame):
    """Lowe's extra orientations (peaks >= 0.8 of the highest): the integer model finds as many as the
    float within 3 % and >= 95 % of the float's (feature, angle within 1 degree) (measured on camera and
    coins: counts within 1 %, 98-99 % found)."""
    f = frame.features
    fi, fa = orientations(frame.orimag, f, cfg, PF)
    ii, ia = di.orientations(frame.orimag, f, cfg, PI)
    n = len(f)
    fx, ix = fi[n:], ii[n:]
    assert abs(len(ix) - len(fx)) <= 0.03 * len(fx), (len(ix), len(fx))
    ia = di.angle_to_rad(ia[n:])
    found = [np.any((ix == j) & (_deg(ia, a) <= 1.0)) for j, a in zip(fx, fa[n:])]
    assert np.mean(found) >= 0.95, np.mean(found)


def test_switch_through_descriptor_params(frame):
    """``DescriptorParams(arithmetic="int")`` makes golden.descriptor.descriptors return the integer
    descriptors, with the float API's types; the float default is untouched; bad values are refused."""
    f = frame.features
    i1, a1, d1 = descriptors(frame.orimag, f, cfg, PI)
    i2, a2, d2 = di.descriptors(frame.orimag, f, cfg, PI)
    assert np.array_equal(i1, i2) and np.array_equal(a1, a2) and np.array_equal(d1, d2)
    assert d1.dtype == np.uint8 and d1.shape == (len(i1), 128) and a1.dtype == np.float64
    assert np.all((a1 >= 0) & (a1 < 2 * math.pi)) and np.all(np.isfinite(a1))
    assert np.array_equal(i1[:len(f)], np.arange(len(f))) and len(i1) > len(f)       # extra peaks
    i3, _, d3 = descriptors(frame.orimag, f, cfg, PF)
    assert PF.arithmetic == "float" and not np.array_equal(d1[:len(f)], d3[:len(f)])
    with pytest.raises(ValueError, match="arithmetic"):
        DescriptorParams(arithmetic="fixed")


def test_cli_param_parses_arithmetic():
    assert parse_key_values(["arithmetic=int"], DescriptorParams, "--param", "x") == {"arithmetic": "int"}


# ---------------------------------------------------------------- (b) arithmetic primitives
def test_isqrt_exact():
    x = np.arange(1 << 16, dtype=np.int64)
    assert np.array_equal(di.isqrt(x, 16), [math.isqrt(int(v)) for v in x])
    y = np.random.default_rng(1).integers(0, 1 << 48, 20000)
    y = np.r_[y, (1 << 48) - 1, [v * v for v in range(1 << 23, (1 << 23) + 50)], [v * v - 1 for v in range(1, 50)]]
    assert np.array_equal(di.isqrt(y, 48), [math.isqrt(int(v)) for v in y])
    with pytest.raises(ValueError):
        di.isqrt(np.array([1 << 48]), 48)


def test_isqrt_fast_equals_digit_by_digit():
    """The model's float-seeded square root (:func:`isqrt_fast`, used by ``normalise``) equals the
    digit-by-digit unit on random 48-bit inputs and at every perfect square boundary tried (k^2 - 1,
    k^2, k^2 + 1 up to 2**48), with the same refusals."""
    rng = np.random.default_rng(6)
    k = np.r_[np.arange(1, 3000), rng.integers(1, 1 << 24, 20000), (1 << 24) - 1]
    y = np.r_[0, rng.integers(0, 1 << 48, 20000), k * k - 1, k * k, k * k + 1, (1 << 48) - 1]
    y = y[y < 1 << 48]
    assert np.array_equal(di.isqrt_fast(y, 48), di.isqrt(y, 48))
    assert np.array_equal(di.isqrt_fast(y[:5000], 62), di.isqrt(y[:5000], 62))      # above 52 bits: the unit
    with pytest.raises(ValueError):
        di.isqrt_fast(np.array([1 << 48]), 48)
    with pytest.raises(ValueError):
        di.isqrt_fast(np.array([-1]), 48)


def test_divider_exact():
    """The restoring divider equals floor division exhaustively over 8-bit quotients of 12-bit
    numerators and on random operands of the widths used (the 45-bit reciprocal, the peak offset);
    udiv (what the model evaluates) equals it."""
    n, d = np.meshgrid(np.arange(1 << 12), np.arange(1, 1 << 8), indexing="ij")
    n, d = n.ravel(), d.ravel()
    ok = (n >> 8) < d
    assert np.array_equal(di.udiv_restoring(n[ok], d[ok], 8), n[ok] // d[ok])
    assert np.array_equal(di.udiv(n[ok], d[ok], 8), n[ok] // d[ok])
    rng = np.random.default_rng(2)
    d = rng.integers(1, 1 << 27, 20000)
    num = np.full(d.shape, 1 << di.RECIP_BITS)
    q = di.udiv_restoring(num, d, di.RECIP_BITS + 1)
    assert np.array_equal(q, num // d) and np.array_equal(di.udiv(num, d, di.RECIP_BITS + 1), q)
    with pytest.raises(ValueError):
        di.udiv(np.array([1 << 10]), np.array([3]), 8)


def test_round_sqrt_byte_exact():
    q = np.arange(255 * 254 + 50, dtype=np.int64)
    b = di.round_sqrt_byte(q)
    assert b.dtype == np.uint8
    assert np.array_equal(b, np.minimum(255, (di.isqrt(4 * q, 20) + 1) >> 1))
    assert np.array_equal(b, np.minimum(255, np.floor(np.sqrt(q) + 0.5)))          # round half up
    assert np.all(di.round_sqrt_byte(np.array([1 << 18, 1 << 40])) == 255)


def test_bit_length_exact():
    x = np.r_[0, 1, np.random.default_rng(3).integers(0, 1 << 62, 5000), (1 << 62) - 1, 1 << 62]
    assert np.array_equal(di.bit_length(x), [int(v).bit_length() for v in x])
    # Below 2**53 (the float64 exponent path): 0, every power of two, its neighbours, random values.
    p = 1 << np.arange(53, dtype=np.int64)
    small = np.r_[0, p, p - 1, p[1:] + 1, (1 << 53) - 1, np.random.default_rng(4).integers(0, 1 << 53, 5000)]
    assert small.max() < 1 << 53
    assert np.array_equal(di.bit_length(small), [int(v).bit_length() for v in small])


def test_packed_bilinear_equals_formula():
    """The model's packed two-word bilinear (``_Image`` + ``_lerp``) equals the plain formula at every
    position of random 10-bit images, including the padded border."""
    rng = np.random.default_rng(4)
    mag = rng.integers(0, 1024, (23, 31))
    img = di._Image(mag, np.zeros_like(mag), 3)
    mp = np.pad(mag, 3)
    y0, x0 = rng.integers(0, mp.shape[0] - 1, 5000), rng.integers(0, mp.shape[1] - 1, 5000)
    fx, fy = rng.integers(0, 64, 5000), rng.integers(0, 64, 5000)
    got = di._lerp(img, y0 * img.stride + x0, fx, fy)
    want = di.bilinear(mp[y0, x0], mp[y0, x0 + 1], mp[y0 + 1, x0], mp[y0 + 1, x0 + 1], fx, fy)
    assert np.array_equal(got, want)


def test_image_padding_equals_numpy_pad():
    """The model's written-out padding equals ``np.pad`` (zeros for magnitudes, edge for orientation
    codes) for every pad width it uses and thin images."""
    rng = np.random.default_rng(9)
    for shape in [(240, 320), (1, 1), (3, 7), (7, 3)]:
        a = rng.integers(0, 36, shape)
        for pad in (0, 1, 20):
            for edge, dt in ((False, np.uint32), (False, np.uint64), (True, np.uint8)):
                want = np.pad(a.astype(dt), pad, mode="edge" if edge else "constant")
                got = di._pad(a, pad, dt, edge)
                assert got.dtype == want.dtype and np.array_equal(got, want), (shape, pad, edge)


def test_packed_bilinear_wide_magnitudes_equal_formula():
    """Magnitudes too wide for the model's 16-bit lanes (here up to 2**20) take its 32-bit-lane words
    and still equal the plain formula; 10-bit magnitudes take the 16-bit lanes."""
    rng = np.random.default_rng(7)
    mag = rng.integers(0, 1 << 20, (17, 19))
    mag[0, 0] = (1 << 20) - 1
    img = di._Image(mag, np.zeros_like(mag), 2)
    assert img.lane == 32 and di._Image(np.full((3, 3), 1023), np.zeros((3, 3), int), 2).lane == 16
    mp = np.pad(mag, 2)
    y0, x0 = rng.integers(0, mp.shape[0] - 1, 3000), rng.integers(0, mp.shape[1] - 1, 3000)
    fx, fy = rng.integers(0, 64, 3000), rng.integers(0, 64, 3000)
    got = di._lerp(img, y0 * img.stride + x0, fx, fy)
    want = di.bilinear(mp[y0, x0], mp[y0, x0 + 1], mp[y0 + 1, x0], mp[y0 + 1, x0 + 1], fx, fy)
    assert np.array_equal(got, want)


def test_lane_bound_holds():
    """Every 32-bit lane of the packed descriptor accumulator stays below 2**32 for any 10-bit
    magnitude (the table build refuses a format where it would not)."""
    t = di.tables(cfg, PI)
    assert 0 < t.lane_bound < 1 << 32


# ---------------------------------------------------------------- a plain re-implementation of the spec
def _plain_sample(mag, ori, px, py, nearest=False):
    """Spec of one sample, written plainly: bilinear at the Q.6-rounded position (zero outside),
    orientation at the nearest pixel of the Q.15 position (clamped to the image)."""
    h, w = mag.shape
    xr, yr = (px + (1 << 8)) >> 9, (py + (1 << 8)) >> 9
    x0, y0, fx, fy = xr >> 6, yr >> 6, xr & 63, yr & 63

    def m(y, x):
        return int(mag[y, x]) if 0 <= y < h and 0 <= x < w else 0
    mm = int(di.bilinear(m(y0, x0), m(y0, x0 + 1), m(y0 + 1, x0), m(y0 + 1, x0 + 1), fx, fy))
    xn, yn = (px + (1 << 14)) >> 15, (py + (1 << 14)) >> 15
    if nearest:
        mm = m(yn, xn) << 12
    return mm, int(ori[min(max(yn, 0), h - 1), min(max(xn, 0), w - 1)])


def _plain_raw(mag, ori, f, theta, t, nearest=False):
    cx = ((int(f["x"]) << 8) + int(f["off_x"])) << 7
    cy = ((int(f["y"]) << 8) + int(f["off_y"])) << 7
    s = int(t.step[(int(f["scale"]) - cfg.orimag_scale) * 256 + int(f["off_s"]) - t.step_lo])
    ti = ((theta + (1 << 3)) >> 4) & 4095
    A = (s * int(t.cos[ti]) + (1 << 13)) >> 14
    B = (s * int(t.sin[ti]) + (1 << 13)) >> 14
    raw = [0] * 128
    for r in range(16):
        for c in range(16):
            U, V = 2 * c - 15, 2 * r - 15
            m, b = _plain_sample(mag, ori, cx + A * U - B * V, cy + B * U + A * V, nearest)
            w = (m * int(t.g_desc[r * 16 + c]) + (1 << 15)) >> 16
            rel = (((int(t.code_angle[b]) - theta) & 0xFFFF) + (1 << 4)) >> 5
            o0, fo = (rel >> 8) & 7, rel & 255
            # Trilinear in eighths: grid column c sits at sub-region coordinate (2c - 3) / 8.
            bx, by = 2 * c - 3, 2 * r - 3
            for yy, wy in ((by // 8, 8 - by % 8), (by // 8 + 1, by % 8)):
                for xx, wx in ((bx // 8, 8 - bx % 8), (bx // 8 + 1, bx % 8)):
                    if 0 <= xx < 4 and 0 <= yy < 4:
                        raw[(yy * 4 + xx) * 8 + o0] += w * (256 - fo) * wx * wy
                        raw[(yy * 4 + xx) * 8 + (o0 + 1) % 8] += w * fo * wx * wy
    return raw


def _plain_bytes(raw):
    e = max(0, max(raw).bit_length() - di.HIST_BITS)
    h = [v >> e for v in raw]
    T = (math.isqrt(sum(v * v for v in h)) * 13107 + (1 << 15)) >> 16
    c = [min(v, T) for v in h]
    if sum(c) == 0:
        return [0] * 128
    R = (1 << 45) // sum(c)
    return [min(255, (math.isqrt(4 * ((v * R) >> 27)) + 1) >> 1) for v in c]


def _plain_theta(mag, ori, f, t, nearest=False):
    cx = ((int(f["x"]) << 8) + int(f["off_x"])) << 7
    cy = ((int(f["y"]) << 8) + int(f["off_y"])) << 7
    s = int(t.step[(int(f["scale"]) - cfg.orimag_scale) * 256 + int(f["off_s"]) - t.step_lo])
    hist = [0] * 36
    for r in range(16):
        for c in range(16):
            m, b = _plain_sample(mag, ori, cx + s * (2 * c - 15), cy + s * (2 * r - 15), nearest)
            hist[b] += (m * int(t.g_ori[r * 16 + c]) + (1 << 15)) >> 16
    for _ in range(2):
        hist = [hist[i - 1] + hist[i] + hist[(i + 1) % 36] for i in range(36)]
    k = hist.index(max(hist))
    left, mid, right = hist[k - 1], hist[k], hist[(k + 1) % 36]
    D, N = 2 * mid - left - right, right - left
    off = 0 if D == 0 else (1 if N >= 0 else -1) * ((256 * abs(N) + D) // (2 * D))
    return (((k * 256 + off) * 58254 + (1 << 12)) >> 13) & 0xFFFF


@pytest.mark.parametrize("nearest", [False, True])
def test_matches_plain_specification(nearest):
    """Orientation, raw histogram and bytes of the vectorised model equal a plain per-sample Python
    re-implementation of the module docstring's formats (no packing, no matmul, no tables beyond the
    ROMs, the trilinear weights written the float's way) on features spread over the frame and the
    octaves, including one in a corner; bilinear and nearest magnitudes."""
    fr = run(load_image("camera"), cfg)
    rng = np.random.default_rng(5)
    f = fr.features[np.sort(rng.choice(len(fr.features), 6, replace=False))]
    corner = empty_features(1)
    corner["x"], corner["y"], corner["scale"], corner["off_x"], corner["off_s"] = 1, 2, 3, -100, 90
    f = np.concatenate([f, corner, fr.features[fr.features["octave"] == 2][:1]])
    p = dataclasses.replace(PI, mag_interp="nearest" if nearest else "bilinear")
    t = di.tables(cfg, p)
    theta, _ = di.dominant_orientation(fr.orimag, f, cfg, p)
    _, raw = di.histograms(fr.orimag, f, cfg, p, theta=theta)
    bytes_ = di.normalise(raw, p)
    for j in range(len(f)):
        mag, ori = fr.orimag[int(f[j]["octave"])]
        assert theta[j] == _plain_theta(mag, ori, f[j], t, nearest), j
        pr = _plain_raw(mag, ori, f[j], int(theta[j]), t, nearest)
        assert raw[j].tolist() == pr, j
        assert bytes_[j].tolist() == _plain_bytes(pr), j


def test_orientation_wide_magnitudes_match_plain_specification():
    """Magnitudes beyond 10 bits (here up to 2**24: the 32-bit-lane words, and histogram bins past
    2**32 in the 64-bit accumulators) give the plain re-implementation's angles."""
    fr = run(load_image("camera"), cfg)
    rng = np.random.default_rng(8)
    orimag = [(rng.integers(1 << 23, 1 << 24, m.shape), o) for m, o in fr.orimag]
    f = fr.features[np.sort(rng.choice(len(fr.features), 5, replace=False))]
    f = np.concatenate([f, fr.features[fr.features["octave"] == 2][:1]])
    theta, hist = di.dominant_orientation(orimag, f, cfg, PI)
    assert di._Image(orimag[0][0], orimag[0][1], 2).lane == 32 and hist.max() >= 1 << 32
    t = di.tables(cfg, PI)
    for j in range(len(f)):
        mag, ori = orimag[int(f[j]["octave"])]
        assert theta[j] == _plain_theta(mag, ori, f[j], t), j


# ---------------------------------------------------------------- (c) integer-ness, edge cases
def test_integer_outputs_and_no_nan():
    """Integer dtypes throughout; an all-zero magnitude image gives all-zero bytes and finite angles
    (no division by zero); the empty feature list works; the bytes of real features are RootSIFT
    (L2 norm 512 within quantisation) and plain with ``root=False``."""
    fr = run(load_image("camera"), cfg)
    f = fr.features[:300]
    zero = [(np.zeros_like(m), o) for m, o in fr.orimag]
    idx, ang, d = di.descriptors(zero, f, cfg, PI)
    assert d.dtype == np.uint8 and not d.any() and np.all(np.isfinite(ang))
    th, raw = di.histograms(fr.orimag, f, cfg, PI)
    assert th.dtype == np.int64 and raw.dtype == np.int64 and raw.min() >= 0
    d = di.normalise(raw, PI)
    assert np.all(np.abs(np.linalg.norm(d.astype(float), axis=1) - 512) < 25)
    plain = di.normalise(raw, dataclasses.replace(PI, root=False))
    assert np.all(np.abs(np.linalg.norm(plain.astype(float), axis=1) - 512) < 25)
    assert not np.array_equal(plain, d)
    i0, a0, d0 = di.descriptors(fr.orimag, empty_features(0), cfg, PI)
    assert i0.shape == (0,) and a0.shape == (0,) and d0.shape == (0, 128) and d0.dtype == np.uint8


def test_other_params_run():
    """The switches the float descriptor has work in integers too (nearest magnitude, fixed region,
    one orientation), and a non-power-of-two quantisation is refused."""
    fr = run(load_image("coins"), cfg)
    f = fr.features[:100]
    for kw in ({"mag_interp": "nearest"}, {"scale_region": False, "root": False, "ori_peaks": 0.0}):
        p = dataclasses.replace(PI, **kw)
        idx, _, d = di.descriptors(fr.orimag, f, cfg, p)
        _, _, dfl = descriptors(fr.orimag, f, cfg, dataclasses.replace(PF, **kw))
        if not kw.get("ori_peaks", 1):
            assert np.array_equal(idx, np.arange(len(f)))
        n = min(len(d), len(dfl), len(f))
        assert np.mean(np.abs(d[:n].astype(int) - dfl[:n].astype(int)) <= 2) >= 0.95
    with pytest.raises(ValueError, match="power-of-two"):
        di.descriptors(fr.orimag, f, cfg, dataclasses.replace(PI, quant=500.0))


# ---------------------------------------------------------------- (d) regression pin
def test_regression_pin():
    """A change of any format shows: the 16-bit angle and the first 24 bytes of the first feature of
    camera (values recorded from this implementation)."""
    fr = run(load_image("camera"), cfg)
    idx, ang, d = di.descriptors(fr.orimag, fr.features[:1], cfg, PI)
    theta = int(round(ang[0] / (2 * math.pi) * 65536))
    assert (theta, d[0, :24].tolist()) == PIN


PIN = (41614, [102, 32, 27, 28, 4, 0, 0, 35, 153, 16, 2, 2, 1, 0, 0, 99, 96, 8, 0, 0, 0, 6, 6, 48])
