"""Config sections on pydantic v2: the one engine, one adapter from its errors to ours, the generated reference.

A section is a :func:`section`: a frozen pydantic dataclass that refuses unknown keys, each field a ``Field``
holding its default and its ``description`` (meaning and unit); bounds are ``Field(gt=, ge=, le=)``, choices
``Literal``, the regions a union discriminated by ``type``. :data:`Float`, :data:`Int`, :data:`Bool` and
:data:`Text` are the strict scalars: a boolean is no number (YAML reads ``yes`` as true), ``2.0`` is no count, a
float is finite, a string is non-empty. Checks that involve several fields are ``model_validator(mode="after")``
methods that raise :func:`fail` with the field's path *inside* the section.

:func:`from_dict` validates plain data (YAML, Hydra's resolved config) against a section or any annotation;
building a section in Python (``PlanSettings(time_limit=-1)``, ``dataclasses.replace``) runs the same rule.
Either way an error is one :class:`BinpickError` ``<field.path>: <cause>``, the path kept as ``.field``.
:func:`reference` renders the JSON schema of a section tree as Markdown, so the docs are generated from the
models, not copied.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from typing import Annotated

from pydantic import AllowInfNan, ConfigDict, Field, Strict, StringConstraints, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass as _pydantic_dataclass

from . import BinpickError

Float = Annotated[float, Strict(), AllowInfNan(False)]  # an int is a float too; a bool is neither
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Text = Annotated[str, Strict(), StringConstraints(min_length=1)]
CONFIG = ConfigDict(extra="forbid")


def fail(path: str, message: str):
    """Raise the one error type, its message starting with the field path, the path kept as ``.field``."""
    e = BinpickError(f"{path}: {message}" if path else message)
    e.field, e.cause = path, message
    raise e


def _join(path: str, name) -> str:
    if name == "" or name is None:
        return path
    if isinstance(name, int):
        return f"{path}[{name}]"
    return f"{path}.{name}" if path else str(name)  # the top level of the config has no prefix


def _field_path(loc, data, keep_last: bool) -> str:
    """pydantic's error location as our field path: a union's member label (the regions' tag, a member type's
    name) is in ``loc`` but not in the data, so the path follows the data and leaves such labels out."""
    path, node = "", data
    for i, k in enumerate(loc):
        if isinstance(node, dict) and k in node:
            node = node[k]
        elif isinstance(node, (list, tuple)) and isinstance(k, int) and 0 <= k < len(node):
            node = node[k]
        elif not (keep_last and i == len(loc) - 1):
            continue
        path = _join(path, k)
    return path


def _cause(err: dict) -> str:
    kind, ctx = err["type"], err.get("ctx") or {}
    if kind == "missing":
        return "required field is missing"
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        return "unknown field (docs/configuration.md and docs/bring-your-own-cell.md list every field)"
    if kind == "union_tag_invalid":
        return f"{ctx['tag']!r} is not one of {ctx['expected_tags'].replace(chr(39), '')}"
    if kind == "literal_error":
        choices = ctx["expected"].replace(" or ", ", ").replace("'", "")
        return f"{err['input']!r} is not one of {choices}"
    msg = err["msg"].replace("Input should be", "must be")
    return f"{msg[0].lower()}{msg[1:]}, got {err['input']!r}"


def binpick_error(e: ValidationError, data, path: str) -> BinpickError:
    """The first of pydantic's errors as one :class:`BinpickError` ``<path>.<field>: <cause>``."""
    err = e.errors()[0]
    where = _join(path, _field_path(err["loc"], data, keep_last=err["type"] == "missing"))
    if err["type"].startswith("union_tag"):  # the tag itself is wrong or absent
        where = _join(where, (err.get("ctx") or {}).get("discriminator", "'type'").strip("'"))
        if err["type"] == "union_tag_not_found":
            return _error(where, "required field is missing")
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, BinpickError):  # a section's own check (fail() in a validator), its path inside it
        return _error(_join(where, getattr(inner, "field", "")), getattr(inner, "cause", str(inner)))
    return _error(where, _cause(err))


def _error(path: str, message: str) -> BinpickError:
    try:
        fail(path, message)
    except BinpickError as e:
        return e


@functools.lru_cache(maxsize=None)
def _adapter(tp) -> TypeAdapter:
    return TypeAdapter(tp)


def _adapter_of(tp) -> TypeAdapter:
    try:
        return _adapter(tp)
    except TypeError:  # an unhashable annotation (Annotated with a FieldInfo)
        return TypeAdapter(tp)


def plain(value):
    """numpy's scalars and arrays as Python numbers and lists (the Python API takes them; strict types would
    refuse an ``np.int64`` count)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(v) for v in value)
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        return value.tolist()
    return value


def from_dict(tp, data, path: str):
    """``data`` (plain: YAML, JSON, Hydra's resolved config, keyword arguments) validated as section or
    annotation ``tp``; ``path`` names it in errors. A missing section (None) is an empty mapping: its defaults."""
    data = {} if data is None and dataclasses.is_dataclass(tp) else plain(data)
    try:
        return _adapter_of(tp).validate_python(data)
    except ValidationError as e:
        raise binpick_error(e, data, path) from None


def section(cls=None, *, path: str | None = None):
    """Make ``cls`` a config section (module doc). ``path``: how errors name a section built directly in Python
    (default: the class name)."""
    if cls is None:
        return functools.partial(section, path=path)
    cls = _pydantic_dataclass(frozen=True, config=CONFIG)(cls)
    init, where = cls.__init__, path if path is not None else cls.__name__
    names = [f.name for f in dataclasses.fields(cls)]

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        args, kwargs = plain(args), plain(kwargs)
        try:
            init(self, *args, **kwargs)
        except ValidationError as e:
            raise binpick_error(e, {**dict(zip(names, args)), **kwargs}, where) from None

    cls.__init__ = __init__
    return cls


def to_dict(obj):
    """The plain (YAML/JSON-able) form of a section tree: tuples become lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


# ---- the reference, from the JSON schema -----------------------------------------------------------------

_BOUNDS = (("exclusiveMinimum", ">"), ("minimum", "≥"), ("exclusiveMaximum", "<"), ("maximum", "≤"))


def _ref(s: dict):
    return s["$ref"].rsplit("/", 1)[1] if "$ref" in s else None


def _type_text(s: dict) -> str:
    """A JSON schema node as a short type description, its bounds and choices included."""
    if "$ref" in s:
        return _ref(s)
    for key in ("anyOf", "oneOf"):
        if key in s:
            return " or ".join(_type_text(m) for m in s[key])
    if "const" in s:
        return f"`{s['const']}`"
    if "enum" in s:
        return f"string (one of {', '.join(s['enum'])})"
    t = s.get("type")
    if t is None:
        return "section"
    if t == "array":
        n = s.get("minItems") if s.get("minItems") == s.get("maxItems") else None
        items = _type_text(s.get("items", {}))
        return f"list of {n} × {items}" if n else f"list of {items}" + (
            f" (≥ {s['minItems']} items)" if s.get("minItems") else "")
    if t == "object":
        values = s.get("additionalProperties")
        return f"map of name → {_type_text(values)}" if isinstance(values, dict) else "map"
    name = {"number": "number", "integer": "integer", "boolean": "bool", "string": "string", "null": "null"}[t]
    bounds = ", ".join(f"{op} {_number(s[k])}" for k, op in _BOUNDS if k in s)
    return f"{name} ({bounds})" if bounds else name


def _number(v) -> str:
    return str(int(v)) if float(v).is_integer() else repr(v)


def _free(s: dict) -> bool:
    """A field of any content (``Any``): a section with its own schema elsewhere (the cell)."""
    return not ({"type", "$ref", "anyOf", "oneOf", "const", "enum"} & set(s))


def _subsections(s: dict) -> list:
    if "$ref" in s:
        return [_ref(s)]
    out = []
    for key in ("anyOf", "oneOf"):
        out += [r for m in s.get(key, ()) for r in _subsections(m)]
    for key in ("items", "additionalProperties"):
        if isinstance(s.get(key), dict):
            out += _subsections(s[key])
    return out


def _path_suffix(s: dict) -> str:
    if s.get("type") == "array" and _subsections(s.get("items", {})):
        return "[]"
    if s.get("type") == "object":
        return ".<name>"
    for m in s.get("anyOf", ()):
        if m.get("type") != "null":
            return _path_suffix(m)
    return ""


def _para(text: str) -> str:
    return "\n\n".join(" ".join(par.split()) for par in (text or "").strip().split("\n\n"))


def defaults(cls) -> dict:
    """Every default of section ``cls`` as plain data, nested sections without a default of their own included
    (their fields' defaults); required fields are left out. What a config node needs so that a YAML states only
    what differs and every field still takes a plain override."""
    schema = _adapter_of(cls).json_schema(mode="serialization")
    defs = schema.get("$defs", {})

    def walk(node):
        out = {}
        for name, s in node.get("properties", {}).items():
            if "default" in s:
                out[name] = s["default"]
            elif "$ref" in s:
                out[name] = walk(defs[_ref(s)])
        return out
    return walk(schema)


def reference(cls, path: str, values: dict | None = None) -> str:
    """Markdown reference of section ``cls`` and every section it contains (one table per section), from its JSON
    schema. ``values`` (a composed config of that section) fills the default column where the value lives in
    the YAML (the run-level sections: conf/ is their home)."""
    schema = _adapter_of(cls).json_schema()
    defs = schema.get("$defs", {})
    out, seen, todo = [], set(), [(cls.__name__, path, values)]
    while todo:
        name, p, vals = todo.pop(0)
        if name in seen:
            continue
        seen.add(name)
        node = defs.get(name, schema if name == cls.__name__ else {})
        out += [f"### `{p}` ({name})", "", _para(node.get("description", "")), "",
                "| field | type | default | meaning |", "|---|---|---|---|"]
        required = set(node.get("required", ()))
        for field, s in node.get("properties", {}).items():
            subs = _subsections(s)
            if subs:
                default = "(its table below)"
            elif isinstance(vals, dict) and field in vals and not _free(s):
                default = f"`{json.dumps(vals[field])}`"
            elif "default" in s:
                default = f"`{json.dumps(s['default'])}`"
            else:
                default = "**required**" if field in required else ""
            out.append(f"| `{field}` | {_type_text(s)} | {default} | {' '.join(s.get('description', '').split())} |")
            for sub in subs:
                nested = vals.get(field) if isinstance(vals, dict) and _path_suffix(s) == "" else None
                todo.append((sub, f"{p}.{field}{_path_suffix(s)}", nested))
        out.append("")
    return "\n".join(out)


__all__ = ["Bool", "Float", "Int", "Text", "fail", "from_dict", "section", "to_dict", "reference", "Field"]
