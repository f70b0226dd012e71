# amaranth: UnusedElaboratable=no
"""The Stratix II devices, the packing of memories into M512/M4K/M-RAM blocks per device, the fit of an
estimate on each device, and the plan's and the CLI's device choice.

No Yosys run except one small block in the CLI test: the packing is checked on synthetic memory lists,
among them the memories of the whole design (``--block top``) at the default configuration and at
``--preset vga``, as Yosys dumped them (``synth.estimate.dumped_memories``) when this test was written.
"""

import dataclasses
import json

import pytest

import sim.cli.synth as cli
from golden.config import SiftConfig
from sim.cli import main
from synth.errors import SynthError
from synth.estimate import RAM_BLOCKS, pack_memories, preferred_ram_kind, ram_block_costs, stratix2_ram_blocks
from synth.platform import (
    DEFAULT_DEVICE,
    DEVICES,
    NoFit,
    device,
    device_fit,
    fit_table,
    format_fit,
    plan,
    shortfall,
    smallest_device,
)

SMALL = SiftConfig(width=48, height=32)

#: ``[depth, width, count]`` of the memories of the whole design (no descriptor engine), from Yosys.
VGA_TOP_MEMORIES = [
    [16, 11, 1], [160, 12, 17], [160, 16, 1], [160, 27, 3], [160, 36, 3], [160, 45, 3], [160, 54, 3],
    [160, 63, 3], [256, 11, 2], [256, 48, 1], [320, 12, 17], [320, 16, 1], [320, 27, 3], [320, 36, 3],
    [320, 45, 3], [320, 54, 3], [320, 63, 3], [512, 48, 2], [640, 12, 18], [640, 16, 1], [640, 27, 3],
    [640, 36, 3], [640, 45, 3], [640, 54, 3], [640, 63, 3], [960, 3, 1], [960, 45, 1], [1920, 3, 1],
    [1920, 45, 1], [3840, 3, 1], [3840, 45, 1]]
DEFAULT_TOP_MEMORIES = [
    [16, 11, 3], [80, 12, 17], [80, 16, 1], [80, 27, 3], [80, 36, 3], [80, 45, 3], [80, 54, 3], [80, 63, 3],
    [128, 48, 1], [160, 12, 17], [160, 16, 1], [160, 27, 3], [160, 36, 3], [160, 45, 3], [160, 54, 3],
    [160, 63, 3], [256, 48, 1], [320, 12, 18], [320, 16, 1], [320, 27, 3], [320, 36, 3], [320, 45, 3],
    [320, 54, 3], [320, 63, 3], [480, 3, 1], [480, 45, 1], [512, 48, 1], [960, 3, 1], [960, 45, 1],
    [1920, 3, 1], [1920, 45, 1]]


def _bits(shapes):
    return sum(d * w * n for d, w, n in shapes)


# ------------------------------------------------------------------------------------------ devices
def test_device_table():
    """Stratix II handbook vol. 1, table 1-1, and the F672/F1020 user I/O counts."""
    want = {  # part: (ALUTs, M512, M4K, M-RAM, RAM bits, 18x18, user I/O)
        "EP2S60F672C3": (48_352, 329, 255, 2, 2_544_192, 144, 492),
        "EP2S90F1020C3": (72_768, 488, 408, 4, 4_520_448, 192, 758),
        "EP2S130F1020C3": (106_032, 699, 609, 6, 6_747_840, 252, 742),
        "EP2S180F1020C3": (143_520, 930, 768, 9, 9_383_040, 384, 742),
    }
    assert list(DEVICES) == list(want), "smallest first"
    for part, (aluts, m512, m4k, mram, bits, mult, io) in want.items():
        d = device(part.lower())
        got = (d.aluts, d.m512, d.m4k, d.mram, d.ram_bits, d.mult18, d.user_io)
        assert got == (aluts, m512, m4k, mram, bits, mult, io)
        assert d.registers == d.aluts and d.mult18 % 4 == 0
        # the datasheet's total RAM bits are its blocks' bits, parity included
        assert d.ram_bits == sum(getattr(d, k) * RAM_BLOCKS[k][0] for k in RAM_BLOCKS)
        assert part == f"{d.device}{d.package}{d.speed}"
    assert DEFAULT_DEVICE == "EP2S60F672C3"


# ------------------------------------------------------------------------------------------ packing
def test_block_costs_use_the_cheapest_aspect_ratio():
    assert ram_block_costs(640, 12) == {"m512": 15, "m4k": 3, "mram": 1}      # 1Kx4 x3, not 512x9 x4
    assert ram_block_costs(3840, 45) == {"m512": 300, "m4k": 40, "mram": 1}   # 512x9: 5 wide x 8 deep
    assert ram_block_costs(4096, 144)["mram"] == 1 and ram_block_costs(4097, 144)["mram"] == 2
    assert ram_block_costs(65536, 9)["mram"] == 1 and ram_block_costs(128, 36)["m4k"] == 1
    assert ram_block_costs(32, 18)["m512"] == 1 and ram_block_costs(64, 18)["m512"] == 2


def test_size_rule():
    assert preferred_ram_kind(64, 16) == "m512"            # 1,024 bits: two M512s' worth
    assert preferred_ram_kind(65, 16) == "m4k"
    assert preferred_ram_kind(4096, 64) == "m4k"           # 262,144 bits: 64 M4Ks' worth
    assert preferred_ram_kind(4097, 64) == "mram"
    assert stratix2_ram_blocks(4097, 64) == {"type": "mram", "blocks": 1}
    # without a device, the packing is the size rule, memory by memory
    shapes = [[48, 8, 2], [320, 8, 3], [8192, 64, 1]]
    got = pack_memories(shapes)
    assert {k: got[k] for k in RAM_BLOCKS} == {"m512": 2, "m4k": 3, "mram": 1} == got["preferred"]
    assert got["moved"] == {} and pack_memories([(48, 8), (48, 8), (320, 8)])["m512"] == 2


def _dev(**kw):
    return dataclasses.replace(DEVICES[DEFAULT_DEVICE], **kw)


def test_rebalance_m4k_into_mram_then_m512():
    # 10 memories of 2 M4K each (640x8) and one of 40 (3840x45): 60 M4K on a device with 30
    shapes = [[640, 8, 10], [3840, 45, 1]]
    assert pack_memories(shapes)["m4k"] == 60
    # one free M-RAM: the 3840x45 goes there first (it frees the most M4Ks per M-RAM), then it fits
    got = pack_memories(shapes, _dev(m4k=30, mram=1, m512=0))
    assert (got["m4k"], got["mram"], got["m512"]) == (20, 1, 0) and got["moved"] == {"m4k->mram": 1}
    # no M-RAM: 640x8 memories go to M512 (10 M512 each: 64x9 x10), as many as fit and as needed
    got = pack_memories(shapes, _dev(m4k=56, mram=0, m512=25))
    assert (got["m4k"], got["m512"], got["moved"]) == (56, 20, {"m4k->m512": 2})
    # a device that holds it moves nothing
    assert pack_memories(shapes, _dev(m4k=60))["moved"] == {}
    # too small whatever the balance: still over, only whole memories moved into free blocks
    got = pack_memories(shapes, _dev(m4k=10, mram=1, m512=5))
    assert got["m4k"] == 20 and got["m512"] == 0 and got["mram"] == 1


def test_rebalance_when_a_preferred_kind_runs_out():
    # two huge memories prefer M-RAM; with one M-RAM the cheaper (in M4Ks) goes back to M4K
    got = pack_memories([[8192, 64, 1], [16384, 36, 1]], _dev(mram=1))
    assert got["preferred"]["mram"] == 2 and got["mram"] == 1
    assert got["m4k"] == ram_block_costs(8192, 64)["m4k"] == 128 and got["moved"] == {"mram->m4k": 1}
    # small memories prefer M512; past the device's M512 they take one M4K each
    got = pack_memories([[32, 18, 12]], _dev(m512=10))
    assert (got["m512"], got["m4k"], got["moved"]) == (10, 2, {"m512->m4k": 2})


def test_whole_design_memories():
    """The whole design's own memories: the default fits the EP2S60 as the size rule has it; ``--preset vga``
    needs 429 M4K blocks by the size rule (the EP2S60 has 255), still 300 after filling the EP2S60's two
    M-RAM and its M512 blocks, and fits the EP2S90 with one memory in M-RAM."""
    assert _bits(DEFAULT_TOP_MEMORIES) == 709_856 and _bits(VGA_TOP_MEMORIES) == 1_399_888
    d = pack_memories(DEFAULT_TOP_MEMORIES, device("EP2S60F672C3"))
    assert (d["m512"], d["m4k"], d["mram"], d["moved"]) == (54, 242, 0, {})
    v60 = pack_memories(VGA_TOP_MEMORIES, device("EP2S60F672C3"))
    assert v60["preferred"] == {"m512": 1, "m4k": 429, "mram": 0}
    assert v60["mram"] == 2 and v60["m4k"] == 300 > 255 and v60["moved"]["m4k->mram"] == 2
    assert v60["m512"] <= 329
    v90 = pack_memories(VGA_TOP_MEMORIES, device("EP2S90F1020C3"))
    assert (v90["m4k"], v90["mram"], v90["moved"]) == (389, 1, {"m4k->mram": 1})


# ------------------------------------------------------------------------------------------ fit
#: The whole design at --preset vga (an estimate of 27,541 ALUTs, 126 multipliers) with its memories.
VGA_NEED = {"block": "top", "aluts": 27_541, "registers": 24_000, "mult18": 126, "memory_shapes": VGA_TOP_MEMORIES,
            "m512": 1, "m4k": 429, "mram": 0}


def test_fit_table_and_smallest_device():
    table = fit_table(VGA_NEED)
    assert [r["device"] for r in table] == list(DEVICES)
    assert [r["fits"] for r in table] == [False, True, True, True]
    r60 = table[0]["resources"]
    assert r60["m4k"] == {"used": 300, "available": 255, "fits": False, "preferred": 429}
    assert r60["aluts"]["fits"] and r60["mult18"]["fits"] and "io" not in r60
    assert smallest_device(VGA_NEED).part == "EP2S90F1020C3"
    # an estimate dict works as its total; the size-rule counts serve when the shapes are missing
    est = {"blocks": [VGA_NEED], "total": VGA_NEED}
    assert smallest_device(est).part == "EP2S90F1020C3"
    no_shapes = {k: v for k, v in VGA_NEED.items() if k != "memory_shapes"}
    assert device_fit(no_shapes, "EP2S90F1020C3")["resources"]["m4k"]["used"] == 429
    assert smallest_device(no_shapes).part == "EP2S130F1020C3"
    lines = format_fit(table).splitlines()
    assert lines[0].split() == ["device", "ALUTs", "registers", "M512", "M4K", "M-RAM", "18x18", "mult", "fits"]
    assert lines[1].split() == ["EP2S60F672C3", "27,541/48,352", "24,000/48,352", "326/329", "300/255!", "2/2",
                                "126/144", "no", "(memories", "moved:", "2", "m4k->mram,", "43", "m4k->m512)"]
    assert lines[2].split()[:7] + lines[2].split()[7:8] == ["EP2S90F1020C3", "27,541/72,768", "24,000/72,768",
                                                          "1/488", "389/408", "1/4", "126/192", "yes"]
    assert format_fit(fit_table(dict(VGA_NEED, io_bits=1_086))).splitlines()[1].split()[7:9] == ["1,086/492", "v"]


def test_no_fit_messages():
    msg = shortfall(device_fit(VGA_NEED, "EP2S60F672C3"), VGA_NEED)
    assert msg.startswith("needs 300 M4K blocks (429 before rebalancing")
    assert "EP2S60F672C3 has 255 M4K blocks" in msg and "smallest Stratix II that holds it: EP2S90F1020C3" in msg
    huge = dict(VGA_NEED, aluts=150_000, mult18=400)
    with pytest.raises(NoFit, match=r"needs 150,000 ALUTs, 400 18x18 multipliers; EP2S180F1020C3 has 143,520 ALUTs, "
                                    r"384 18x18 multipliers \(no Stratix II holds it\)"):
        smallest_device(huge)
    assert issubclass(NoFit, SynthError)
    with pytest.raises(SynthError, match="not an area estimate"):
        device_fit({"aluts": 1}, DEFAULT_DEVICE)
    with pytest.raises(SynthError, match="no total"):
        smallest_device({"blocks": [], "total": None})


def test_io_fits_as_virtual_pins_unless_pins_are_required():
    need = dict(VGA_NEED, io_bits=1_086)
    r = device_fit(need, "EP2S90F1020C3")["resources"]["io"]
    assert r == {"used": 1_086, "available": 758, "fits": True, "virtual_pins": True}
    pins = dict(need, virtual_pins=False)
    assert not device_fit(pins, "EP2S90F1020C3")["fits"]
    with pytest.raises(NoFit, match="1,086 user I/O pins"):
        smallest_device(pins)
    assert device_fit(dict(pins, io_bits=700), "EP2S90F1020C3")["fits"]


# ------------------------------------------------------------------------------------------ plan
def test_plan_picks_or_refuses_the_device(tmp_path):
    p = plan(SMALL, tmp_path / "auto", block="arbiter", part="auto", need=VGA_NEED)
    assert p["device"] == "EP2S90F1020C3" and p["fit"]["fits"]
    qsf = p["qsf"].read_text()
    assert "DEVICE EP2S90F1020C3" in qsf and "# device chosen: the smallest Stratix II" in qsf
    # an explicit part the estimate does not fit: one line with the numbers, nothing written
    with pytest.raises(NoFit, match=r"^needs 300 M4K blocks .*EP2S60F672C3 has 255 M4K blocks .*EP2S90F1020C3\)$"):
        plan(SMALL, tmp_path / "refused", block="arbiter", part="EP2S60F672C3", need=VGA_NEED)
    assert not (tmp_path / "refused").exists()
    # explicit and big enough; without an estimate the part is taken as it is
    assert plan(SMALL, tmp_path / "130", block="arbiter", part="EP2S130F1020C3", need=VGA_NEED)["device"] \
        == "EP2S130F1020C3"
    assert plan(SMALL, tmp_path / "plain", block="arbiter", part="EP2S180F1020C3")["fit"] is None
    with pytest.raises(SynthError, match="auto needs an area estimate"):
        plan(SMALL, tmp_path / "x", block="arbiter", part="auto")
    # pins required: the plan's own I/O bits count (the arbiter has 206 <= 492)
    p = plan(SMALL, tmp_path / "pins", block="arbiter", part="auto", need=dict(VGA_NEED, m4k=0, memory_shapes=[]),
             virtual_pins=False)
    assert p["device"] == "EP2S60F672C3" and p["fit"]["resources"]["io"]["used"] == p["io_bits"] == 206


# ------------------------------------------------------------------------------------------ CLI
def test_cli_device_auto_writes_fit(tmp_path, capsys):
    out = tmp_path / "syn"
    assert main(["synth", "--block", "arbiter", "--device", "auto", "--out", str(out),
                 "--set", "width=48", "--set", "height=32"]) == 0          # auto implies --estimate
    printed = capsys.readouterr().out
    assert "fit of arbiter on each Stratix II" in printed
    assert "smallest Stratix II that holds it: EP2S60F672C3" in printed
    est = json.loads((out / "estimate.json").read_text())
    assert est["fit"]["smallest"] == est["plan_device"] == "EP2S60F672C3"
    assert [r["device"] for r in est["fit"]["devices"]] == list(DEVICES)
    assert est["fit"]["devices"][0]["resources"]["io"]["used"] == 206
    assert "DEVICE EP2S60F672C3" in (out / "sift_arbiter.qsf").read_text()


def test_cli_refuses_a_device_too_small(tmp_path, capsys, monkeypatch):
    """An estimate that does not fit the explicit device: exit 2, one line with the numbers, the estimate
    written and no plan; without --device the plan goes to the smallest that holds it."""
    def fake_estimate(cfg, blocks, **kw):
        row = dict(VGA_NEED, block=blocks[-1])
        return {"device": DEFAULT_DEVICE, "family": "Stratix II", "capacity": {}, "blocks": [row], "total": row,
                "skipped": {}, "config": {}}

    monkeypatch.setattr(cli, "estimate", fake_estimate)
    monkeypatch.setattr(cli, "format_table", lambda est: "(table)")
    out = tmp_path / "small"
    assert main(["synth", "--block", "arbiter", "--estimate", "--device", "EP2S60F672C3", "--out", str(out),
                 "--set", "width=48", "--set", "height=32"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs 300 M4K blocks" in err and "EP2S60F672C3 has 255" in err
    assert "no plan written" in err
    assert sorted(f.name for f in out.iterdir()) == ["estimate.json"]
    out = tmp_path / "chosen"
    assert main(["synth", "--block", "arbiter", "--estimate", "--out", str(out),
                 "--set", "width=48", "--set", "height=32"]) == 0
    printed = capsys.readouterr().out
    assert "EP2S90F1020C3 plan of arbiter" in printed and "300/255!" in printed
    assert json.loads((out / "estimate.json").read_text())["plan_device"] == "EP2S90F1020C3"
