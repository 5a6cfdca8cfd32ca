"""Typed config sections: frozen dataclasses whose fields carry their documentation, read by ONE rule.

A section is a ``@dataclass(frozen=True)``; each field is declared with :func:`option`, which holds the default,
a one-line description and the checks (``above``/``minimum``/``maximum``, ``length``, ``choices``). :func:`from_dict`
turns a plain mapping (YAML, Hydra's resolved config) into the dataclass, field by field, by the type
annotation:

- ``float``: any real number but a boolean, finite, within the bounds (``checked_number``); ``int`` likewise and
  integral; ``bool`` only true/false (YAML's ``yes`` is a boolean too, and refused where a number is meant);
- ``str``; ``X | None`` (null allowed); ``tuple[float, ...]`` (a list, ``length`` numbers when given);
- a nested section, a ``tuple[Section, ...]`` (list of mappings), a ``dict[str, X]``;
- ``A | B``: for a mapping with a ``type`` key, the member section whose ``type`` field has that choice (a
  tagged union: the regions' ``bin`` and ``boxes``); otherwise the first member that accepts the value.

Unknown keys are refused (a typo must not silently keep the default), required fields (no default) must be
given. Every error is one :class:`BinpickError` whose message starts with the dotted field path, which it also
carries as ``error.field``. After a section is built its ``validate(path)`` runs, if it has one, for checks that
involve several fields. A field declared with ``set_by="sweep.time_limit"`` is filled from that other key of the
config and refused in its own section (one place to set it). :func:`check` applies the same rule to a section built
directly in Python (``PlanSettings(time_limit=-1)``). :func:`reference` renders the documentation of a section
tree as Markdown, so the docs are generated from the schema, not copied.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import MISSING

from . import BinpickError, checked_number

_NONE = type(None)


def fail(path: str, message: str):
    """Raise the one error type, its message starting with the field path, the path kept as ``.field``."""
    e = BinpickError(f"{path}: {message}")
    e.field = path
    raise e


def option(default=MISSING, doc: str = "", *, factory=MISSING, above=None, minimum=None, maximum=None,
           length=None, choices=None, set_by=None):
    """A documented field. ``default`` (or ``factory`` for mutable ones) absent: the field is required.
    ``set_by``: the config key this field is filled from (not settable in its own section)."""
    meta = {"doc": doc, "above": above, "minimum": minimum, "maximum": maximum, "length": length, "choices": choices,
            "set_by": set_by}
    if factory is not MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _hints(cls):
    return typing.get_type_hints(cls)


def _is_union(tp) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _convert(tp, value, path: str, meta: dict):
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if _is_union(tp):
        if value is None:
            if _NONE in args:
                return None
            fail(path, "must be given (null is not allowed here)")
        members = [a for a in args if a is not _NONE]
        tagged = _tagged(members, value, path)
        if tagged is not None:
            return from_dict(tagged, value, path)
        errors = []
        for member in members:
            try:
                return _convert(member, value, path, meta)
            except BinpickError as e:
                errors.append(e)
        raise errors[0]
    if tp is typing.Any:
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            fail(path, f"must be true or false, got {value!r}")
        return value
    if tp is float or tp is int:
        try:
            return checked_number(value, path, integer=tp is int, minimum=meta.get("minimum"), above=meta.get("above"),
                                  maximum=meta.get("maximum"))
        except BinpickError as e:  # (the one rule for numbers, with the path as data)
            e.field = path
            raise
    if tp is str:
        if not isinstance(value, str) or not value:
            fail(path, f"expected a non-empty string, got {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            fail(path, f"{value!r} is not one of {', '.join(meta['choices'])}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            fail(path, f"expected a list, got {value!r}")
        n = meta.get("length")
        if n is not None and len(value) != n:
            fail(path, f"expected {n} values, got {len(value)} ({list(value)!r})")
        item = args[0]
        inner = {k: v for k, v in meta.items() if k in ("above", "minimum", "maximum")}
        return tuple(_convert(item, v, f"{path}[{i}]", inner) for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            fail(path, f"expected a mapping, got {value!r}")
        inner = {k: v for k, v in meta.items() if k in ("above", "minimum", "maximum", "length")}
        return {str(k): _convert(args[1], v, f"{path}.{k}", inner) for k, v in value.items()}
    raise TypeError(f"typed: unsupported annotation {tp!r} at {path}")  # a schema bug, not bad input


def _tag_choices(cls) -> tuple:
    f = {f.name: f for f in dataclasses.fields(cls)}.get("type") if dataclasses.is_dataclass(cls) else None
    return tuple(f.metadata.get("choices") or ()) if f is not None else ()


def _tagged(members, value, path: str):
    """The member section a mapping's ``type`` names (None: not a tagged union); an unknown type is an error."""
    tags = {t: m for m in members for t in _tag_choices(m)}
    if not tags or not isinstance(value, dict) or "type" not in value:
        return None
    if value["type"] not in tags:
        fail(_join(path, "type"), f"{value['type']!r} is not one of {', '.join(tags)}")
    return tags[value["type"]]


def convert(tp, value, path: str):
    """``value`` read as annotation ``tp`` (a section, a union of sections, ...) by the one rule."""
    return _convert(tp, value, path, {})


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name  # the top level of the config has no prefix


def from_dict(cls, d, path: str):
    """Build section ``cls`` from mapping ``d`` (see the module doc); ``path`` names it in errors."""
    if d is None:
        d = {}
    if not isinstance(d, dict):
        fail(path, f"expected a mapping, got {d!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    settable = {n for n, f in fields.items() if not f.metadata.get("set_by")}
    unknown = sorted(set(d) - settable, key=str)
    if unknown:
        if unknown[0] in fields:
            fail(_join(path, unknown[0]), f"is set by {fields[unknown[0]].metadata['set_by']}, not here")
        fail(_join(path, unknown[0]), f"unknown field; known fields are {sorted(settable)}")
    hints, kwargs = _hints(cls), {}
    for name, f in fields.items():
        where = _join(path, name)
        if name not in d:
            if f.default is MISSING and f.default_factory is MISSING:
                fail(where, "required field is missing")
            continue
        kwargs[name] = _convert(hints[name], d[name], where, dict(f.metadata))
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(path)
    return obj


def check(obj, path: str) -> None:
    """The rule of :func:`from_dict` for a section built directly (its ``__post_init__`` calls this): every field
    by its type and bounds, then ``validate``."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        _convert(hints[f.name], to_dict(getattr(obj, f.name)), _join(path, f.name), dict(f.metadata))
    check_more = getattr(obj, "validate", None)
    if check_more is not None:
        check_more(path)


def to_dict(obj):
    """The plain (YAML/JSON-able) form of a section tree: tuples become lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def _type_name(tp, length=None) -> str:
    if _is_union(tp):
        return " or ".join("null" if a is _NONE else _type_name(a, length) for a in typing.get_args(tp))
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return tp.__name__
    if origin is tuple:
        return f"list of {length} {_type_name(args[0])}s" if length else f"list of {_type_name(args[0])}s"
    if origin is dict:
        return f"map of name → {_type_name(args[1])}"
    return {float: "number", int: "integer", bool: "bool", str: "string", typing.Any: "section"}.get(tp, str(tp))


def _default_text(f, values) -> str:
    if f.metadata.get("set_by"):
        return f"from `{f.metadata['set_by']}`"
    if values is not None and f.name in values:  # the value the composed config gives (conf/ is its home)
        return f"`{json.dumps(to_dict(values[f.name]))}`"
    if f.default is MISSING and f.default_factory is MISSING:
        return "**required**"
    value = f.default if f.default is not MISSING else f.default_factory()
    return f"`{json.dumps(to_dict(value))}`"


def reference(cls, path: str, values: dict | None = None) -> str:
    """Markdown reference of section ``cls`` and every section it contains (one table per section). ``values``
    (a composed config of that section) fills the default column where the value lives in the YAML."""
    out, seen, todo = [], set(), [(cls, path, values)]
    while todo:
        c, p, vals = todo.pop(0)
        if c in seen:
            continue
        seen.add(c)
        doc = "\n\n".join(" ".join(par.split()) for par in (c.__doc__ or "").strip().split("\n\n"))
        out += [f"### `{p}` ({c.__name__})", "", doc, "", "| field | type | default | meaning |", "|---|---|---|---|"]
        hints = _hints(c)
        for f in dataclasses.fields(c):
            tp = hints[f.name]
            checks = ", ".join(f"{k} {v}" for k, v in (("> ", f.metadata.get("above")),
                                                       ("≥ ", f.metadata.get("minimum")),
                                                       ("≤ ", f.metadata.get("maximum"))) if v is not None)
            extra = f" ({checks.replace('  ', ' ')})" if checks else ""
            if f.metadata.get("choices"):
                extra += f" (one of {', '.join(f.metadata['choices'])})"
            subs = _sections(tp)
            shown = None if subs or tp is typing.Any else vals  # a section's value is its own table
            default = "(its table below)" if subs else _default_text(f, shown)
            out.append(f"| `{f.name}` | {_type_name(tp, f.metadata.get('length'))}{extra} | {default} | "
                       f"{f.metadata.get('doc', '')} |")
            for sub in subs:
                sub_vals = vals.get(f.name) if isinstance(vals, dict) and typing.get_origin(tp) not in (tuple, dict) \
                    else None
                todo.append((sub, f"{p}.{f.name}" + ("[]" if typing.get_origin(tp) is tuple else "")
                             + (".<name>" if typing.get_origin(tp) is dict else ""), sub_vals))
        out.append("")
    return "\n".join(out)


def _sections(tp):
    if dataclasses.is_dataclass(tp):
        return [tp]
    return [s for a in typing.get_args(tp) for s in _sections(a)]


__all__ = ["fail", "option", "from_dict", "convert", "check", "to_dict", "reference"]
