"""The configuration object: derived constants and validation."""

import math

import pytest

from golden import DEFAULT, ConfigError, SiftConfig
from golden.config import integer_gaussian_kernel


def test_defaults_match_the_paper():
    """The paper's structure in the default; where the default's arithmetic differs (docs/design.md "Deviations
    from the paper"), the paper preset restores the paper's."""
    from golden.config import preset
    c = DEFAULT
    assert (c.width, c.height, c.octaves, c.scales) == (320, 240, 3, 6)
    assert c.fifo_depths == (127, 256, 512)
    assert (c.cordic_iterations, c.cordic_int_bits, c.cordic_frac_bits) == (5, 11, 8)
    assert (c.mag_bits, c.ori_bins) == (10, 36)
    assert (c.dog_bits, c.dog_signed, c.dog_frac_bits, c.row_frac_bits, c.dog_round_bits) == (9, True, 3, 4, 4)
    assert (c.kp_int_bits, c.kp_frac_bits, c.edge_r, c.refine_margin) == (20, 8, 10, 64)
    # The OV7725's QVGA timing (576 clocks per line, 278 lines per frame) at 30 frames/s.
    assert c.blanking == (256, 38) and c.frame_clocks == 576 * 278
    assert c.clocks == {"pixel": 576 * 278 * 30, "kp": 75e6, "orimag": 100e6}
    assert c.frame_rate == 30.0
    p = c.replace(**preset("paper"))
    assert (p.dog_bits, p.dog_signed, p.dog_frac_bits, p.row_frac_bits, p.dog_round_bits) == (5, False, 0, 0, 0)
    assert (p.refine_margin, p.extremum_tiebreak, p.kp_hz, p.refine_threshold_fx) == (0, False, 50e6, 128)


def test_camera_timing_and_derived_buffers():
    vga = SiftConfig(width=640, height=480, cordic_units=(3, 1))
    assert vga.blanking == (144, 30) and vga.pixel_clock_hz == 784 * 510 * 30
    assert SiftConfig(width=640, height=480, h_blank=0, v_blank=10).frame_clocks == 640 * 490
    # OriMag FIFOs: one CORDIC at 100 MHz (4.76 M pixels/s) just keeps up with the 4.80 MHz QVGA line
    # (a backlog of ~3 pixels per line, gone in the blanking): the minimum depth. At VGA one module
    # cannot keep up at all (12 MHz): the depth is capped at one line and the shortfall is reported.
    from golden.config import orimag_backlog, orimag_shortfall
    assert DEFAULT.orimag_fifo_depths == (16, 16, 16)
    assert 2 < orimag_backlog(DEFAULT, 0) < 4 and orimag_shortfall(DEFAULT, 0) is None
    assert orimag_shortfall(SiftConfig(width=640, height=480), 0) is not None
    assert SiftConfig(width=640, height=480).orimag_fifo_depths[0] == 1024
    # three modules at VGA: no backlog in octave 0; octaves 1 + 2 on one module: a burst on every 4th line
    assert orimag_backlog(vga, 0) == 0 and 200 < orimag_backlog(vga, 1) < 256
    assert vga.orimag_fifo_depths == (16, 256, 256)
    with pytest.raises(ConfigError, match="v_blank 1 is too short"):
        SiftConfig(v_blank=1)
    with pytest.raises(ConfigError, match="cordic_units"):
        SiftConfig(cordic_units=(0, 1))
    with pytest.raises(ConfigError, match="kp_cores"):
        SiftConfig(kp_cores=3)


def test_kernels_have_end_taps_zero_or_one_and_are_symmetric():
    for ko in DEFAULT.kernels:
        assert len(ko) == DEFAULT.scales
        for k in ko:
            assert len(k) == 7 and k == k[::-1] and k[0] in (0, 1) and max(k) == k[3] <= 255


def test_kernel_sigma_close_to_target():
    for inc, eff in zip(DEFAULT.increments, DEFAULT.kernel_sigmas):
        for a, b in zip(inc, eff):
            assert abs(a - b) / a < 0.05


def test_norm_multiplier_rounds_like_division():
    for ko in DEFAULT.kernels:
        for k in ko:
            n = sum(k)
            mult, shift = DEFAULT.norm(k)
            assert mult < 1 << DEFAULT.norm_bits
            bad = [acc for acc in range(0, 255 * n + 1)
                   if ((acc * mult + (1 << (shift - 1))) >> shift) != (2 * acc + n) // (2 * n)]
            # multiply-and-shift differs from exact rounding only on exact .5 ties, if at all
            assert all(2 * (acc % n) == n for acc in bad)


def test_cordic_table():
    c = DEFAULT
    # atan(2^-i) in 1/256 of a 10-degree bin: 45, 26.565, 14.036, 7.125, 3.576 degrees (pinned literals)
    assert c.cordic_atan == (1152, 680, 359, 182, 92)
    assert abs(c.cordic_gain - 1.647) < 2e-3
    assert int(255 * math.sqrt(2) * c.cordic_gain) == 593  # the paper's "594" fits 10 bits


@pytest.mark.parametrize("kw, msg", [
    ({"fifo_depths": (0, 256, 512)}, "depth must be >= 1"),
    ({"fifo_depths": (127, 256)}, "one depth per octave"),
    ({"sigma0": 2.5}, "cannot hold"),
    ({"width": 40, "height": 30, "octaves": 4, "fifo_depths": (1, 2, 3, 4)}, "smaller than the 7-tap kernel"),
    ({"kernel_taps": 5}, "must be 7"),
    ({"width": 0}, "positive integer"),
    ({"seed_scale": 3}, "seed_scale"),
    ({"dog_bits": 13}, "dog_bits"),
    ({"dog_signed": False, "dog_bits": 12}, "dog_bits"),
    ({"kp_hz": 0}, "kp_hz"),
])
def test_impossible_values_raise_clear_errors(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        SiftConfig(**kw)


def test_integer_kernel_rejects_unholdable_sigma():
    _, _, err = integer_gaussian_kernel(3.0)
    assert err > 0.1
    k, s, err = integer_gaussian_kernel(1.25)
    assert k[0] == 1 and abs(s - 1.25) < 0.05 and err < 0.1


def test_config_is_frozen_and_replace_revalidates():
    with pytest.raises(Exception):
        DEFAULT.width = 3
    assert DEFAULT.replace(dog_signed=True, dog_bits=9).dog_max == 255
    with pytest.raises(ConfigError):
        DEFAULT.replace(octaves=6)
