"""Sweep files (TOML) -> one frozen :class:`SweepSpec`: a base case and the variants of it to run.

A sweep varies keys of a base case by their dotted TOML path (``machine.hexapod.leg_diameter``)::

    [sweep]
    base = "paper-ellipsoid-cap.toml"      # relative to the sweep file
    toolpath = "cl.csv"                     # optional, as --toolpath (relative to the sweep file)
    checks = "none"                         # optional, as --checks (default "scene,cut")
    formats = ["json", "csv"]               # optional, each variant's files, as --format (default all)
    metric = "failed_steps"                 # optional, the column sweep.html plots

    [sweep.grid]                            # full factorial, first key slowest
    "machine.hexapod.leg_diameter" = [96, 99]

    [sweep.zip]                             # in lockstep: equal lengths, row k of each
    "machine.hexapod.ell" = [150, 160]
    "tool.radius" = [2.5, 3.0]

    [sweep.sample]                          # Latin hypercube (scipy.stats.qmc), n points
    n = 8
    seed = 1
    "machine.hexapod.base_cone_deg" = [40, 50]   # [low, high]

The variants are the product grid x zip x sample, in that nesting (grid outermost); a
section left out is a factor of one. Each variant is the base case's TOML with its
swept keys set (a missing table on the way is created), its ``[case] name`` set to
``<base name>-<variant>`` (unless swept) and its ``[expect]`` dropped (the sweep's
``[sweep.expect]`` applies instead): :func:`psk_verify.io.case.load_case` then
validates it as it would a case file, so a bad value is that variant's error only.
Variants are named ``v000``, ``v001``... in this order (at least three digits).

Every read goes through :mod:`psk_verify.io.casefile` (file and dotted key in every
error, the same size and depth limits as a case file); a key of the sweep file nobody
reads is a warning, as in a case file.
"""
from __future__ import annotations

import copy
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .casefile import CaseDocument, Section
from ..errors import InputError

__all__ = ["SweepSpec", "Variant", "read_sweep", "set_dotted", "swept_key_unread", "MAX_VARIANTS", "SECTIONS"]

MAX_VARIANTS = 100_000
"""Most variants one sweep file may ask for: the table and the per-variant folders grow with it."""
SECTIONS = ("grid", "zip", "sample")
_PART = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class Variant:
    """One variant: its number in the sweep, its name and its swept values (key order of the sweep)."""

    index: int
    name: str
    values: tuple[tuple[str, Any], ...]

    def label(self) -> str:
        """``v003[machine.hexapod.leg_diameter=96]``: the variant's name and values (pytest ids, progress)."""
        return f"{self.name}[{','.join(f'{k}={_text(v)}' for k, v in self.values)}]"


def _text(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(v).replace(" ", "")


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, read and expanded (see the module docstring for the keys)."""

    path: Path
    base: Path
    base_data: dict  # the base case's TOML (parsed by the guarded reader); copied per variant
    base_name: str
    toolpath: Path | None
    checks: str  # as --checks; the runner validates the names
    formats: tuple[str, ...] | None  # None: every format
    metric: str | None
    keys: tuple[str, ...]  # the swept keys, in column order (grid, zip, sample)
    section_of: dict  # key -> "grid" | "zip" | "sample"
    variants: tuple[Variant, ...]
    expect: dict | None = None  # [sweep.expect] without its "variant" table, raw
    variant_expect: dict = field(default_factory=dict)  # variant name -> raw overrides
    warnings: tuple[str, ...] = ()

    @property
    def file(self) -> str:
        return str(self.path)

    def key_where(self, key: str) -> str:
        """The sweep file's dotted key that names a swept key (``sweep.grid."machine.hexapod.ell"``)."""
        return f'sweep.{self.section_of[key]}."{key}"'

    def variant_data(self, variant: Variant) -> dict:
        """The variant's case TOML: the base with the swept keys set (see the module docstring)."""
        data = copy.deepcopy(self.base_data)
        data.pop("expect", None)
        if "case.name" not in self.keys:
            case = data.get("case")
            if not isinstance(case, dict):
                case = data["case"] = {} if case is None else case
            if isinstance(case, dict):
                case["name"] = f"{self.base_name}-{variant.name}"
        for key, value in variant.values:
            set_dotted(data, key, copy.deepcopy(value), self.file, self.key_where(key))
        return data


def set_dotted(data: dict, key: str, value: Any, file: str = "sweep", where: str | None = None) -> None:
    """Set ``data[a][b][c] = value`` for ``key = "a.b.c"``, creating missing tables; a
    value on the way that is not a table is an :class:`InputError` naming ``where``."""
    parts = key.split(".")
    d = data
    for i, p in enumerate(parts[:-1]):
        nxt = d.get(p)
        if nxt is None:
            nxt = d[p] = {}
        if not isinstance(nxt, dict):
            raise InputError(file, where or key, f"{'.'.join(parts[:i + 1])} is not a table in the base case, so {key} cannot be set")
        d = nxt
    if isinstance(d.get(parts[-1]), dict):
        raise InputError(file, where or key, f"{key} is a table in the base case; sweep a key inside it")
    d[parts[-1]] = value


def _check_key(sec: Section, key: str) -> None:
    parts = key.split(".")
    if len(parts) < 2 or not all(_PART.match(p) for p in parts):
        raise sec.error(f'"{key}"', "expected the dotted path of a case key (table.key, e.g. \"machine.hexapod.leg_diameter\"; "
                                    "parts of letters, digits, _ and -)")
    if parts[0] in ("expect", "sweep"):
        raise sec.error(f'"{key}"', f"[{parts[0]}] is not a case key a sweep can vary")


def _values(sec: Section, key: str, value: Any) -> list:
    where = f'"{key}"'
    if not isinstance(value, list) or not value:
        raise sec.error(where, f"expected a non-empty array of the values to sweep, got {value!r}"[:200])
    for k, v in enumerate(value):
        if isinstance(v, dict):
            raise sec.error(where, f"value {k + 1} is a table; sweep the keys inside it instead")
    return list(value)


def _grid(sec: Section) -> tuple[list[str], list[tuple]]:
    keys, lists = [], []
    for key, value in sec.data.items():
        _check_key(sec, key)
        sec.mark_used(key)
        keys.append(key)
        lists.append(_values(sec, key, value))
    return keys, list(itertools.product(*lists)) if keys else [()]


def _zip(sec: Section) -> tuple[list[str], list[tuple]]:
    keys, lists = [], []
    for key, value in sec.data.items():
        _check_key(sec, key)
        sec.mark_used(key)
        vals = _values(sec, key, value)
        if lists and len(vals) != len(lists[0]):
            raise sec.error(f'"{key}"', f"has {len(vals)} values, {keys[0]} has {len(lists[0])}: zipped keys need as many values each")
        keys.append(key)
        lists.append(vals)
    return keys, list(zip(*lists)) if keys else [()]


def _sample(sec: Section) -> tuple[list[str], list[tuple]]:
    if not sec.data:
        return [], [()]
    n = sec.integer("n", minimum=1)
    seed = sec.integer("seed", 0, minimum=0)
    keys, ranges = [], []
    for key, value in sec.data.items():
        if key in ("n", "seed"):
            continue
        _check_key(sec, key)
        try:
            r = sec.array(key, (2,))  # [low, high], finite numbers
        except InputError as exc:  # name the key as the file writes it (quoted: it holds dots)
            raise InputError(exc.file, sec.key(f'"{key}"'), exc.message) from None
        if not r[0] < r[1]:
            raise sec.error(f'"{key}"', f"expected [low, high] with low < high, got [{r[0]:g}, {r[1]:g}]")
        keys.append(key)
        ranges.append(r)
    if not keys:
        raise sec.error(None, "no key to sample: give ranges as \"table.key\" = [low, high]")
    if n > MAX_VARIANTS:
        raise sec.error("n", f"expected at most {MAX_VARIANTS:,} samples, got {n}")
    from scipy.stats import qmc

    lo, hi = np.array(ranges).T
    try:
        engine = qmc.LatinHypercube(d=len(keys), rng=np.random.default_rng(seed))
    except TypeError:  # scipy < 1.15 names it seed
        engine = qmc.LatinHypercube(d=len(keys), seed=np.random.default_rng(seed))
    points = qmc.scale(engine.random(n), lo, hi)
    return keys, [tuple(float(x) for x in row) for row in points]


def read_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep file and its base case's TOML; expand the variants.

    Raises :class:`InputError` (exit 2) for a bad sweep file or an unreadable base
    (the base is parsed here, by the case reader's guarded :class:`CaseDocument`; its
    values are validated per variant, by :func:`psk_verify.io.case.load_case`)."""
    path = Path(path)
    doc = CaseDocument(path)
    root = doc.root()
    sw = root.table("sweep", required=True)
    base_rel = sw.string("base")
    if not base_rel.strip() or "\x00" in base_rel:
        raise sw.error("base", f"expected the base case file (relative to the sweep file), got {base_rel[:60]!r}")
    base = (path.parent / base_rel).resolve()
    base_doc = CaseDocument(base)  # its own errors name the base file
    toolpath = None
    if sw.has("toolpath"):
        rel = sw.string("toolpath")
        if not rel.strip() or "\x00" in rel:
            raise sw.error("toolpath", f"expected a CL file name (relative to the sweep file), got {rel[:60]!r}")
        toolpath = (path.parent / rel).resolve()
    checks = sw.string("checks", "scene,cut")
    formats = None
    if sw.has("formats"):
        raw = sw.data["formats"]
        sw.mark_used("formats")
        if not isinstance(raw, list) or not raw or not all(isinstance(x, str) for x in raw):
            raise sw.error("formats", f"expected a non-empty array of format names, got {raw!r}"[:200])
        formats = tuple(raw)
    metric = sw.string("metric", None) if sw.has("metric") else None

    sections = {name: sw.table(name) for name in SECTIONS}
    gk, grid = _grid(sections["grid"])
    zk, zipped = _zip(sections["zip"])
    sk, sampled = _sample(sections["sample"])
    keys = gk + zk + sk
    if not keys:
        raise sw.error(None, "no key to vary: give [sweep.grid], [sweep.zip] or [sweep.sample]")
    section_of: dict[str, str] = {}
    for name, ks in (("grid", gk), ("zip", zk), ("sample", sk)):
        for k in ks:
            if k in section_of:
                raise sections[name].error(f'"{k}"', f"is swept in [sweep.{section_of[k]}] too: each key in one section")
            section_of[k] = name
    for a in keys:  # a key and a key inside it cannot both be set
        for b in keys:
            if b.startswith(a + "."):
                raise sections[section_of[b]].error(f'"{b}"', f"lies inside {a}, which is swept too")
    total = len(grid) * len(zipped) * len(sampled)
    if total > MAX_VARIANTS:
        raise sw.error(None, f"{total:,} variants, more than the {MAX_VARIANTS:,} a sweep may run")
    width = max(3, len(str(total - 1)))
    variants = []
    for k, (g, z, s) in enumerate(itertools.product(grid, zipped, sampled)):
        variants.append(Variant(k, f"v{k:0{width}d}", tuple(zip(keys, g + z + s))))

    expect, per_variant = None, {}
    if sw.has("expect"):
        es = sw.table("expect")
        raw = dict(es.data)
        vt = raw.pop("variant", None)
        if vt is not None:
            vs = es.table("variant")
            names = {v.name for v in variants}
            for name, table in vt.items():
                if name not in names:
                    raise vs.error(name, f"no such variant (this sweep has {variants[0].name}..{variants[-1].name})")
                if not isinstance(table, dict):
                    raise vs.error(name, f"expected a table of expectations, got {table!r}"[:200])
                per_variant[name] = table
        _mark_all(es, es.data)
        expect = raw
    case_table = base_doc.data.get("case")
    base_name = case_table.get("name") if isinstance(case_table, dict) else None
    if not isinstance(base_name, str) or not base_name.strip():
        base_name = base.stem
    warnings = tuple(f"{doc.file}: unknown key {k} (ignored)" for k in doc.unused_keys())
    return SweepSpec(path=path, base=base, base_data=base_doc.data, base_name=base_name, toolpath=toolpath, checks=checks,
                     formats=formats, metric=metric, keys=tuple(keys), section_of=section_of, variants=tuple(variants),
                     expect=expect, variant_expect=per_variant, warnings=warnings)


def _mark_all(sec: Section, data: dict) -> None:
    for k, v in data.items():
        sec.mark_used(k)
        if isinstance(v, dict):
            _mark_all(Section(sec.doc, v, sec.key(k)), v)


def swept_key_unread(spec: SweepSpec, unknown_keys) -> str | None:
    """The first swept key a loaded variant's case did not read (``unknown_keys``: the
    case's :attr:`~psk_verify.io.case.Case.unknown_keys`), or None: a misspelt key
    would otherwise sweep nothing."""
    for key in spec.keys:
        if any(key == u or key.startswith(u + ".") for u in unknown_keys):
            return key
    return None
