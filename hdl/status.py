"""The status ports of the top level (:class:`hdl.top.SiftTop`), in one table: :data:`STATUS`.

Each block keeps its monitors in one member of a layout of :mod:`hdl.layouts`; the top level shows
each block's as one status port. An entry of the table (:class:`StatusPort`) says, for one port:

* ``name``: the port of :class:`~hdl.top.SiftTop` (and the prefix of its Verilog ports, which the
  simulators and the Verilator harness name: the names predate the table and stay);
* ``block``: the block whose monitors it carries (the table's own name for it);
* ``layout``: the function of :mod:`hdl.layouts` that gives one block's layout, ``params`` its arguments
  from the configuration, ``count`` the number of blocks in the port (an array: one per octave, one
  per Kp core) or None for a single one, ``init`` the init values of one;
* ``domain``: the clock domain the port lives in at the top level;
* ``descriptors``: whether the port exists only with the descriptor engine (``descriptors=True``);
* :meth:`StatusPort.decode`: the port's value (a packed int, or a ``data.Const``) as the plain Python
  the simulation driver and its reports use: a dict of ints per block (nested lists for array
  fields), a list of them for an array port; ``merge`` then combines the blocks of an array port
  into one dict (the Kp cores' cycle accounting, added up).

What derives from it: the status members of :class:`~hdl.top.SiftTop`, the status entries of
:func:`hdl.top.port_domains`, and the decoding of the monitors in :mod:`sim.system.driver`.

* ``camera_status`` (pixel): the camera interface's overrun flag and lost-pixel counts
  (:func:`~hdl.layouts.camera_monitor_layout`).
* ``fifo`` (pixel): per octave, the DoG->Kp FIFO's occupancy and drops
  (:func:`~hdl.layouts.fifo_monitor_layout`).
* ``kp_stats`` (pixel, snapshot from the kp domain): per Kp core, its cycle accounting
  (:func:`~hdl.layouts.kp_stats_layout`); decoded summed over the cores (:func:`merge_kp_stats`).
* ``desc_status`` (orimag, with descriptors only): the descriptor engine's monitors
  (:func:`~hdl.layouts.desc_status_layout`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from amaranth.lib import data

from .layouts import (
    DESC_STATUS_INIT,
    KP_STATS_INIT,
    camera_monitor_layout,
    desc_status_layout,
    fifo_monitor_layout,
    frame_count_bits,
    kp_stats_layout,
)

__all__ = ["StatusPort", "STATUS", "status_ports", "status_port", "plain", "merge_kp_stats"]


def plain(value):
    """A ``data.Const`` (or a plain int, returned as is) as Python: a dict for a ``StructLayout``, a
    list for an ``ArrayLayout``, ints at the leaves (signed fields decoded)."""
    if not isinstance(value, data.Const):
        return int(value)
    layout = value.shape()
    if isinstance(layout, data.ArrayLayout):
        return [plain(value[i]) for i in range(layout.length)]
    return {name: plain(value[name]) for name, _ in layout}


def merge_kp_stats(stats: list) -> dict:
    """Kp cycle accounting of several cores (or runs) as one (:func:`~hdl.layouts.kp_stats_layout`'s
    fields but the per-outcome counts): the ``_min`` fields their minimum, the ``_max`` fields their
    maximum, the counts added; {} for none."""
    if not stats:
        return {}
    out = {}
    for k in stats[0]:
        if k == "outcomes":
            continue
        vals = [int(s[k]) for s in stats]
        out[k] = min(vals) if k.endswith("_min") else max(vals) if k.endswith("_max") else sum(vals)
    return out


def _no_params(cfg) -> dict:
    return {}


@dataclasses.dataclass(frozen=True)
class StatusPort:
    """One status port of the top level (the module docstring)."""
    name: str
    block: str
    layout: Callable[..., data.Layout]
    domain: str
    params: Callable[[object], dict] = _no_params
    count: Callable[[object], int] | None = None
    init: dict | None = None
    descriptors: bool = False
    merge: Callable[[list], dict] | None = None

    def block_layout(self, cfg) -> data.Layout:
        """One block's monitors: ``layout(**params(cfg))``."""
        return self.layout(**self.params(cfg))

    def shape(self, cfg) -> data.Layout:
        """The port's layout: one block's, or an ``ArrayLayout`` of ``count(cfg)`` of them."""
        one = self.block_layout(cfg)
        return one if self.count is None else data.ArrayLayout(one, self.count(cfg))

    def init_value(self, cfg):
        """The port's init (``wiring.Out(..., init=)``): ``init``, once per block of an array port."""
        if self.init is None or self.count is None:
            return self.init
        return [self.init] * self.count(cfg)

    def decode(self, cfg, value):
        """The port's value (packed int or ``data.Const``) as plain Python (:func:`plain`), its blocks
        merged into one dict when the port has a ``merge``."""
        if not isinstance(value, data.Const):
            value = data.Const(self.shape(cfg), int(value))
        out = plain(value)
        return out if self.merge is None else self.merge(out)


def _camera_params(cfg) -> dict:
    return {"frame_bits": frame_count_bits(cfg)}


def _fifo_params(cfg) -> dict:
    return {"depth": max(cfg.fifo_depths), "frame_bits": frame_count_bits(cfg)}


def _octaves(cfg) -> int:
    return cfg.octaves


def _kp_cores(cfg) -> int:
    return len(cfg.kp_groups)


def _cfg_param(cfg) -> dict:
    return {"cfg": cfg}


#: The table: every status port of :class:`hdl.top.SiftTop`, in port order.
STATUS = (
    StatusPort("camera_status", "camera", camera_monitor_layout, "pixel", params=_camera_params),
    StatusPort("fifo", "fifo", fifo_monitor_layout, "pixel", params=_fifo_params, count=_octaves),
    StatusPort("kp_stats", "kp", kp_stats_layout, "pixel", count=_kp_cores, init=KP_STATS_INIT,
               merge=merge_kp_stats),
    StatusPort("desc_status", "descriptor", desc_status_layout, "orimag", params=_cfg_param,
               init=DESC_STATUS_INIT, descriptors=True),
)

_BY_NAME = {p.name: p for p in STATUS}


def status_ports(descriptors: bool = True) -> tuple:
    """The entries of the ports a top level with (or without) the descriptor engine has."""
    return tuple(p for p in STATUS if descriptors or not p.descriptors)


def status_port(name: str) -> StatusPort:
    """The entry of the status port ``name``."""
    return _BY_NAME[name]
