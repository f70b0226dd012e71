# amaranth: UnusedElaboratable=no
"""The status table (hdl.status.STATUS) against the top level, port_domains and the driver's decoding.

(a) the status ports of SiftTop (with and without descriptors) are exactly the table's, each as wide as
    the table's layout and as the block member it shows; (b) ``port_domains`` agrees with the table (and
    is the hand-kept list it replaced); (c) each decoder turns a value built from its layout, every leaf
    field set to its own value, into the plain dict the driver and its reports use.
"""

import pytest
from amaranth.hdl import Shape, Value
from amaranth.lib import data

from golden import DEFAULT, SiftConfig
from hdl.camera import CameraInput
from hdl.descriptor import DescriptorEngine
from hdl.kp import KpBlock
from hdl.layouts import frame_count_bits
from hdl.status import STATUS, status_port, status_ports
from hdl.top import SiftTop, port_domains
from sim.backends.plan import unpack

TINY = SiftConfig(width=32, height=24, octaves=2, fifo_depths=(127, 256), kp_border=3,
                  pixel_hz=4e6, kp_hz=48e6, orimag_hz=96e6)
TWO_CORES = SiftConfig(width=64, height=48, kp_cores=2)
CONFIGS = {"tiny": TINY, "two_cores": TWO_CORES, "default": DEFAULT}


def _status_members(top) -> dict:
    """The top level's status ports, found without the table: its outputs that are data layouts (not
    streams, not the 1-bit busy flags)."""
    return {name: m for name, m in top.signature.members.items()
            if m.is_port and isinstance(m.shape, data.Layout)}


def _block_member(name: str, cfg):
    """The shape of the block member the top level's status port ``name`` is driven from (hdl/top.py)."""
    if name == "camera_status":
        return CameraInput(frame_count_bits(cfg)).signature.members["monitor"].shape
    if name == "fifo":
        return KpBlock(cfg).signature.members["fifo"].shape
    if name == "kp_stats":
        return KpBlock(cfg).signature.members["stats"].shape
    if name == "desc_status":
        return DescriptorEngine(cfg).signature.members["status"].shape
    raise AssertionError(f"no block member known for status port {name!r}")


#: The status ports of the top level, without and with the descriptor engine.
PORTS = {False: ["camera_status", "fifo", "kp_stats"], True: ["camera_status", "fifo", "kp_stats", "desc_status"]}


@pytest.mark.parametrize("which, descriptors", [("tiny", False), ("two_cores", False), ("default", False),
                                                ("default", True)])
def test_every_status_port_is_in_the_table(which, descriptors):
    cfg = CONFIGS[which]
    top = SiftTop(cfg, descriptors=descriptors)
    ports = _status_members(top)
    table = [p.name for p in status_ports(descriptors)]
    assert sorted(ports) == sorted(table)
    assert list(ports) == table == PORTS[descriptors]
    for p in status_ports(descriptors):
        shape = p.shape(cfg)
        assert len(Value.cast(getattr(top, p.name))) == Shape.cast(shape).width == shape.size, p.name
        assert ports[p.name].shape == shape, p.name
        assert Shape.cast(_block_member(p.name, cfg)).width == shape.size, p.name
        one = p.block_layout(cfg)
        assert one == p.layout(**p.params(cfg))
        if p.count is not None:
            assert shape == data.ArrayLayout(one, p.count(cfg))
        assert ports[p.name].init == p.init_value(cfg)


#: ``port_domains`` as it was listed by hand before the table (the status ports are now the table's).
HAND_KEPT = {"camera": "pixel", "features": "kp", "camera_status": "pixel", "fifo": "pixel", "kp_stats": "pixel",
             "busy_pixel": "pixel", "busy_kp": "kp", "busy_orimag": "orimag",
             "descriptors": "orimag", "desc_status": "orimag"}


@pytest.mark.parametrize("which", sorted(CONFIGS))
def test_port_domains_agree_with_the_table(which):
    cfg = CONFIGS[which]
    pd = port_domains(cfg)
    for p in STATUS:
        assert pd[p.name] == p.domain, p.name
    assert pd == HAND_KEPT | {f"orimag__{o}": "orimag" for o in range(cfg.octaves)}
    # every top-level port has a domain, and port_domains names nothing else
    top = SiftTop(DEFAULT, descriptors=True) if which == "default" else SiftTop(cfg)
    names = set()
    for name, m in top.signature.members.items():
        names |= {f"{name}__{o}" for o in range(m.dimensions[0])} if m.dimensions else {name}
    assert names <= set(pd)
    assert set(pd) - names <= ({"descriptors", "desc_status"} if which != "default" else set())


def _leaves(shape, offset=0, path=()):
    """``(path, offset, width, signed)`` of every leaf field of ``shape``."""
    if isinstance(shape, data.ArrayLayout):
        w = Shape.cast(shape.elem_shape).width
        for i in range(shape.length):
            yield from _leaves(shape.elem_shape, offset + i * w, path + (i,))
    elif isinstance(shape, data.Layout):
        for name, f in shape:
            yield from _leaves(f.shape, offset + f.offset, path + (name,))
    else:
        sh = Shape.cast(shape)
        yield path, offset, sh.width, sh.signed


def _distinct(shape):
    """``(packed int, {path: value})``: leaf k set to ``k + 1`` with its top bit set (1 for a 1-bit field)."""
    bits, want = 0, {}
    for k, (path, off, w, signed) in enumerate(_leaves(shape)):
        v = 1 if w == 1 else ((k + 1) % (1 << (w - 1))) | (1 << (w - 1))
        bits |= v << off
        want[path] = v - (1 << w) if signed and w > 1 else v
    return bits, want


def _nest(want: dict):
    """``{path: value}`` as nested dicts (string keys) and lists (int keys)."""
    root = {}
    for path, v in want.items():
        node = root
        for a, b in zip(path, path[1:]):
            node = node.setdefault(a, {})
        node[path[-1]] = v

    def fix(n):
        if not isinstance(n, dict):
            return n
        if n and all(isinstance(k, int) for k in n):
            return [fix(n[i]) for i in range(len(n))]
        return {k: fix(v) for k, v in n.items()}
    return fix(root)


#: What the driver's ``kp_status`` holds: the fields of one core but the outcomes, combined over the cores.
KP_MIN = ("cand_cycles_min", "check_cycles_min")
KP_MAX = ("cand_cycles_max", "check_cycles_max")


def _kp_expected(cores: list) -> dict:
    out = {}
    for k in cores[0]:
        if k == "outcomes":
            continue
        vals = [c[k] for c in cores]
        out[k] = min(vals) if k in KP_MIN else max(vals) if k in KP_MAX else sum(vals)
    return out


@pytest.mark.parametrize("which", sorted(CONFIGS))
@pytest.mark.parametrize("name", [p.name for p in STATUS])
def test_decoder_round_trip(which, name):
    cfg = CONFIGS[which]
    p = status_port(name)
    shape = p.shape(cfg)
    bits, want = _distinct(shape)
    assert len(set(want.values())) > len(want) // 2            # the fields really differ
    plain = _nest(want)
    expected = {"kp_stats": _kp_expected}.get(name, lambda v: v)(plain)
    got = p.decode(cfg, bits)
    assert got == expected
    assert p.decode(cfg, data.Const(shape, bits)) == expected
    # the keys and types the driver and the JSON reports had from the backends' decoder
    old = unpack(shape, bits)
    assert got == (_kp_expected(old) if name == "kp_stats" else old)
    assert list(got if isinstance(got, dict) else got[0]) == list(expected if isinstance(expected, dict)
                                                                  else expected[0])
    if name == "fifo":
        assert isinstance(got, list) and len(got) == cfg.octaves
    elif name == "kp_stats":
        assert sorted(got) == sorted(set(p.block_layout(cfg).members) - {"outcomes"})
    else:
        assert sorted(got) == sorted(p.block_layout(cfg).members)
    assert all(type(v) is int for v in want.values())
