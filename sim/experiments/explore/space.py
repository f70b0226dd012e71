"""SPACE files (the format: :mod:`sim.experiments.explore`): reading the TOML, checking every key and
value, expanding [grid] and [[point]] into :class:`Point` s."""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import pathlib

try:
    import tomllib
except ImportError:                       # Python 3.10
    import tomli as tomllib

from golden.config import DEFAULT, PRESETS, ConfigError, SiftConfig
from golden.descriptor import DEFAULT_PARAMS, DESCRIPTOR_PRESETS, DescriptorParams
from golden.match import MATCH_RATIO
from synth.verilog import BLOCKS

from ...io import DATA, PHOTOS, RATIO_RANGE, UserError, check_ratio

__all__ = ["MEASUREMENTS", "OBJECTIVES", "SPACES", "Point", "Space", "space_names", "read_space", "load_space",
           "parse_space"]

MEASUREMENTS = ("accuracy", "area", "cycles", "throughput")
#: The accuracy figures the Pareto front can use (pooled values of :func:`.tasks._pool_accuracy`).
OBJECTIVES = ("correct", "correct_rate", "repeatability", "matches", "features_per_frame")
SPACES = pathlib.Path(__file__).resolve().parents[1] / "spaces"
QUICK_ACCURACY = {"images": list(PHOTOS[:2]), "transforms": ["rot30", "scale0.8"]}
TOP_KEYS = {"name", "description", "measure", "references", "objective", "base", "grid", "point", "accuracy",
            "cycles", "area"}


# ------------------------------------------------------------------------------------------ SPACE
@dataclasses.dataclass(frozen=True)
class Point:
    label: str
    cfg: SiftConfig
    params: object                  # golden.descriptor.DescriptorParams
    fields: dict                    # what the SPACE set for this point (grid / point / preset)
    mark: str | None = None         # "default" / "paper" reference


@dataclasses.dataclass
class Space:
    name: str
    origin: str
    description: str
    measure: tuple
    points: list
    accuracy: dict
    cycles: dict
    area: dict
    objective: str
    doc: dict


def space_names() -> list[str]:
    """The bundled SPACE files (``sim/experiments/spaces/NAME.toml``)."""
    return sorted(p.stem for p in SPACES.glob("*.toml"))


def read_space(src) -> tuple[dict, str]:
    """``(document, origin)`` of a SPACE: a path to a TOML file or a bundled name."""
    p = pathlib.Path(src)
    if not p.exists() and not p.suffix and (SPACES / f"{src}.toml").is_file():
        p = SPACES / f"{src}.toml"
    if not p.exists():
        raise UserError(f"SPACE {src}: no such file (bundled SPACEs: {', '.join(space_names())})")
    if p.is_dir():
        raise UserError(f"SPACE {src}: is a directory, not a TOML file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"SPACE {src}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"SPACE {src}: not valid TOML ({str(e).splitlines()[0]})") from None
    return doc, str(src)


def load_space(src, **overrides) -> Space:
    doc, origin = read_space(src)
    return parse_space(doc, origin, **overrides)


def _suggest(name, known) -> str:
    close = difflib.get_close_matches(name, known, n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _field_types(cls) -> dict:
    return {f.name: (f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type)))
            for f in dataclasses.fields(cls)}


def _convert(where: str, name: str, t: str, v):
    """A TOML value as the type ``t`` of a dataclass field (``where`` names it in errors)."""
    def bad(what):
        return UserError(f"{where} {name}: {what}, got {v!r}")

    if name == "fifo_depths":
        if isinstance(v, int) and not isinstance(v, bool):
            return ("each", v)            # expanded to one per octave once the octaves are known
        if isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) for x in v):
            return tuple(v)
        raise bad("a depth or a list of depths (integers)")
    if t == "bool":
        if isinstance(v, bool):
            return v
        if isinstance(v, int) and v in (0, 1):
            return bool(v)
        raise bad("true or false")
    if t == "int":
        if isinstance(v, int) and not isinstance(v, bool):
            return v
        raise bad("an integer")
    if "float" in t:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
        if "None" in t and isinstance(v, str) and v.lower() in ("none", "auto"):
            return None
        raise bad("a number" + (' or "auto"' if "None" in t else ""))
    if t == "str":
        if isinstance(v, str):
            return v
        raise bad("a string")
    raise bad(f"unsupported field type {t}")


def _table(where, v) -> dict:
    if not isinstance(v, dict):
        raise UserError(f"{where} must be a table, got {v!r}")
    return v


def _settings(where: str, table: dict, *, lists: bool, label: bool = False) -> tuple[dict, dict, object]:
    """``(config fields, descriptor params, preset)`` of a [base] / [grid] / [[point]] table. With
    ``lists``, every value must be a non-empty list (a grid axis) and the result holds lists."""
    ctypes, ptypes = _field_types(SiftConfig), _field_types(DescriptorParams)
    cfg, par, preset = {}, {}, None

    def axis(key, v):
        if not lists:
            return [v]
        if not isinstance(v, list):
            raise UserError(f"{where} {key}: a grid value is a list of values, got {v!r}")
        if not v:
            raise UserError(f"{where} {key}: empty list (an empty grid has no point)")
        return v

    for key, v in table.items():
        if key == "label" and label:
            continue
        if key == "preset":
            names = axis(key, v)
            for n in names:
                if not isinstance(n, str) or n not in PRESETS:
                    raise UserError(f"{where} preset: unknown preset {n!r} (known: {', '.join(PRESETS)})")
            preset = names if lists else names[0]
        elif key == "param":
            for pk, pv in _table(f"{where} param", v).items():
                if pk not in ptypes:
                    raise UserError(f"{where} param.{pk}: unknown descriptor parameter{_suggest(pk, ptypes)}")
                vals = [_convert(f"{where} param.", pk, ptypes[pk], x) for x in axis(f"param.{pk}", pv)]
                par[pk] = vals if lists else vals[0]
        elif key in ctypes:
            vals = [_convert(where, key, ctypes[key], x) for x in axis(key, v)]
            cfg[key] = vals if lists else vals[0]
        else:
            raise UserError(f"{where}: unknown field {key!r}{_suggest(key, list(ctypes) + ['preset', 'param'])}")
    return cfg, par, preset


def _fmt(v) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, tuple) and v and v[0] == "each":
        return str(v[1])
    if isinstance(v, (tuple, list)):
        return ":".join(str(x) for x in v)
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def _make_point(where, label, preset, base, fields, params, mark=None) -> Point:
    kw = dict(PRESETS.get(preset or "default", {}))
    kw.update(base[0])
    kw.update(fields)
    depths = kw.get("fifo_depths")
    if isinstance(depths, tuple) and depths and depths[0] == "each":
        kw["fifo_depths"] = (depths[1],) * int(kw.get("octaves", DEFAULT.octaves))
    try:
        cfg = SiftConfig(**kw)
    except (ConfigError, TypeError) as e:
        raise UserError(f"{where} ({label}): bad configuration: {e}") from None
    pkw = dict(DESCRIPTOR_PRESETS.get(preset or "default", {}))
    pkw.update(base[1])
    pkw.update(params)
    try:
        par = dataclasses.replace(DEFAULT_PARAMS, **pkw)
    except (ValueError, TypeError) as e:
        raise UserError(f"{where} ({label}): bad descriptor parameter: {e}") from None
    shown = ({"preset": preset} if preset and preset != base[2] else {}) | {k: _fmt(v) for k, v in fields.items()} \
        | {f"param.{k}": _fmt(v) for k, v in params.items()}
    return Point(label=label, cfg=cfg, params=par, fields=shown, mark=mark)


def _str_list(where, v, known=None) -> list:
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise UserError(f"{where}: a non-empty list of names, got {v!r}")
    if known is not None:
        for x in v:
            if x not in known:
                raise UserError(f"{where}: unknown {x!r}{_suggest(x, list(known))} (known: {', '.join(known)})")
    return list(v)


def _options(where, table, allowed) -> dict:
    t = _table(where, table)
    for k in t:
        if k not in allowed:
            raise UserError(f"{where}: unknown key {k!r}{_suggest(k, list(allowed))} (known: {', '.join(allowed)})")
    return t


def parse_space(doc: dict, origin: str = "SPACE", *, sets: dict | None = None, measure=None, images=None,
                frames=None, batch=None, quick: bool = False) -> Space:
    """Validate a SPACE document and expand it into points (see :mod:`sim.experiments.explore`). Every mistake
    raises :class:`UserError` with one line naming ``origin`` and the problem. ``sets`` (``--set``) are
    [base] fields; ``measure``, ``images``, ``frames``, ``batch``, ``quick`` override the file."""
    # heavy: kept off `siftrtl --help` (which imports this module): evaluate: datasets, skimage
    from ..evaluate import TRANSFORMS

    pre = f"SPACE {origin}:"
    for k in doc:
        if k not in TOP_KEYS:
            raise UserError(f"{pre} unknown key {k!r}{_suggest(k, list(TOP_KEYS))} "
                            f"(known: {', '.join(sorted(TOP_KEYS))})")
    name = doc.get("name", pathlib.Path(origin).stem)
    if not isinstance(name, str):
        raise UserError(f"{pre} name must be a string")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise UserError(f"{pre} description must be a string")
    meas = doc.get("measure", list(MEASUREMENTS)) if measure is None else list(measure)
    meas = _str_list(f"{pre} measure", meas, MEASUREMENTS)
    if "throughput" in meas and "cycles" not in meas:
        meas.append("cycles")            # throughput is computed from the cycle measurement
    meas = tuple(m for m in MEASUREMENTS if m in meas)
    refs = doc.get("references", True)
    if not isinstance(refs, bool):
        raise UserError(f"{pre} references must be true or false, got {refs!r}")
    objective = doc.get("objective", "correct")
    if objective not in OBJECTIVES:
        raise UserError(f"{pre} objective: unknown {objective!r} (known: {', '.join(OBJECTIVES)})")

    base_cfg, base_par, base_preset = _settings(f"{pre} [base]", _table(f"{pre} [base]", doc.get("base", {})),
                                                lists=False)
    base_cfg.update(sets or {})            # --set: already typed by sim.cli.options
    base = (base_cfg, base_par, base_preset)

    points = []
    if "grid" in doc:
        g = _table(f"{pre} [grid]", doc["grid"])
        if not g:
            raise UserError(f"{pre} [grid] is empty (an empty grid has no point)")
        gc, gp, gpre = _settings(f"{pre} [grid]", g, lists=True)
        axes = [("preset", None, gpre)] if gpre else []
        axes += [("cfg", k, v) for k, v in gc.items()] + [("par", k, v) for k, v in gp.items()]
        for combo in itertools.product(*[a[2] for a in axes]):
            preset, fields, params = base_preset, {}, {}
            for (kind, k, _), v in zip(axes, combo):
                if kind == "preset":
                    preset = v
                elif kind == "cfg":
                    fields[k] = v
                else:
                    params[k] = v
            parts = ([f"preset={preset}"] if gpre else []) + [f"{k}={_fmt(v)}" for k, v in fields.items()] \
                + [f"param.{k}={_fmt(v)}" for k, v in params.items()]
            label = " ".join(parts)
            points.append(_make_point(f"{pre} [grid]", label, preset, base, fields, params))
    plist = doc.get("point", [])
    if not isinstance(plist, list):
        raise UserError(f"{pre} point must be an array of tables ([[point]])")
    for i, pt in enumerate(plist):
        where = f"{pre} [[point]] {i + 1}"
        pt = _table(where, pt)
        label = pt.get("label")
        if label is not None and not isinstance(label, str):
            raise UserError(f"{where} label must be a string")
        fields, params, preset = _settings(where, pt, lists=False, label=True)
        label = label or " ".join(([f"preset={preset}"] if preset else [])
                                  + [f"{k}={_fmt(v)}" for k, v in fields.items()]
                                  + [f"param.{k}={_fmt(v)}" for k, v in params.items()]) or "base"
        points.append(_make_point(where, label, preset or base_preset, base, fields, params))
    if not points:
        raise UserError(f"{pre} no point: give a [grid] table and/or [[point]] tables")
    if refs:
        for ref in ("default", "paper"):
            points.append(_make_point(f"{pre} reference", f"{ref} (reference)", ref,
                                      (base_cfg, base_par, None), {}, {}, mark=ref))

    # --- measurement inputs ---
    acc = _options(f"{pre} [accuracy]", doc.get("accuracy", {}), ("images", "transforms", "ratios", "quick", "tol"))
    if quick or acc.get("quick", False) is True:
        acc = {**QUICK_ACCURACY, **{k: v for k, v in acc.items() if k in ("ratios", "tol")}}
    bundled_names = sorted(p.stem for p in DATA.glob("*.png"))
    acc_images = _str_list(f"{pre} [accuracy] images", acc.get("images", list(PHOTOS)), bundled_names)
    acc_tr = _str_list(f"{pre} [accuracy] transforms", acc.get("transforms", list(TRANSFORMS)), list(TRANSFORMS))
    ratios = acc.get("ratios", [MATCH_RATIO, 0.8])
    try:
        if not isinstance(ratios, list) or not ratios:
            raise ValueError
        for r in ratios:
            check_ratio(r)
    except ValueError:
        raise UserError(f"{pre} [accuracy] ratios: a list of numbers {RATIO_RANGE}, got {ratios!r}") from None
    tol = acc.get("tol", 3.0)
    if not isinstance(tol, (int, float)) or isinstance(tol, bool) or tol <= 0:
        raise UserError(f"{pre} [accuracy] tol must be a number > 0, got {tol!r}")
    accuracy = {"images": acc_images, "transforms": {t: list(TRANSFORMS[t]) for t in acc_tr},
                "ratios": sorted({float(r) for r in ratios}), "tol": float(tol)}

    cyc = _options(f"{pre} [cycles]", doc.get("cycles", {}), ("images", "frames", "batch"))
    cyc_images = images if images else cyc.get("images", list(PHOTOS))
    cyc_images = _str_list(f"{pre} [cycles] images", list(cyc_images))
    nf = frames if frames is not None else cyc.get("frames")       # None: every frame of the images
    if nf is not None and (not isinstance(nf, int) or isinstance(nf, bool) or nf < 1):
        raise UserError(f"{pre} frames must be an integer >= 1, got {nf!r}")
    bt = batch if batch is not None else cyc.get("batch", 5)
    if not isinstance(bt, int) or isinstance(bt, bool) or bt < 0:
        raise UserError(f"{pre} batch must be an integer >= 0 (0: all frames in one run), got {bt!r}")
    if (images or frames is not None) and "cycles" not in meas:
        raise UserError(f"{pre} --images/--frames choose the cycle measurement's frames, which this SPACE "
                        f"does not measure (measure = {list(meas)})")
    cycles = {"images": cyc_images, "frames": nf, "batch": bt}

    ar = _options(f"{pre} [area]", doc.get("area", {}), ("block",))
    block = ar.get("block", "top")
    if block not in BLOCKS:
        raise UserError(f"{pre} [area] block: unknown {block!r} (known: {', '.join(BLOCKS)})")
    area = {"block": block}
    return Space(name=name, origin=origin, description=desc, measure=meas, points=points, accuracy=accuracy,
                 cycles=cycles, area=area, objective=objective, doc=doc)
