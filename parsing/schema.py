"""Attribute schemas: a sport's semantic attributes and the grammar that turns them into an action label and back.

A schema is a TOML data file (`parsing/schemas/<sport>.toml`, or any path): `attributes` (each a name, its
values and, when a label spells it, one code per value) and `forms`. A form is one shape of label: a
`pattern` (attribute names, or literal text prefixed with "="), the values it allows (`allowed`, default: all)
and the attributes it fixes (`fixed`). Every form determines every attribute, so a label decodes to a full set
of attributes. `encode` uses the first form that admits the attributes; `decode` the one form whose pattern
matches. Loading checks all of it, including that no label is spelled by two attribute sets.
"""
from __future__ import annotations

import itertools
import re
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Mapping

from parsing.errors import AttributeValueError, MissingFileError, SchemaError

__all__ = ["Attribute", "Form", "Schema", "load_schema", "SCHEMA_DIR", "available_schemas"]

SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"


@dataclass(frozen=True)
class Attribute:
    name: str
    values: tuple[str, ...]
    codes: tuple[str, ...] | None     # one per value when some form's pattern spells the attribute

    def index(self, value: str) -> int:
        try:
            return self.values.index(str(value))
        except ValueError:
            raise AttributeValueError(f"unknown {self.name} {value!r} (one of {', '.join(self.values)})") from None


@dataclass(frozen=True)
class Form:
    name: str
    pattern: tuple[str, ...]            # attribute names, or "=literal"
    allowed: Mapping[str, tuple[str, ...]]
    fixed: Mapping[str, str]


@dataclass(frozen=True, eq=False)
class Schema:
    name: str
    version: str
    label: str                          # what a label is called ("dive number")
    attributes: tuple[Attribute, ...]
    forms: tuple[Form, ...]
    source: str = "<memory>"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.attributes)

    def attribute(self, name: str) -> Attribute:
        for a in self.attributes:
            if a.name == name:
                return a
        raise AttributeValueError(f"schema {self.name} has no attribute {name!r} (has {', '.join(self.names)})")

    # ------------------------------------------------------------------ grammar
    def _admits(self, form: Form, attrs: Mapping[str, str]) -> bool:
        return all(attrs[k] == v for k, v in form.fixed.items()) and \
            all(attrs[k] in form.allowed[k] for k in form.allowed)

    def check(self, attrs: Mapping[str, str]) -> dict[str, str]:
        """Attributes as strings, every one known and with a known value; AttributeValueError otherwise."""
        extra = sorted(set(attrs) - set(self.names))
        if extra:
            raise AttributeValueError(f"schema {self.name} has no attribute {extra[0]!r} (has {', '.join(self.names)})")
        missing = [n for n in self.names if n not in attrs]
        if missing:
            raise AttributeValueError(f"{self.label}: attribute {missing[0]!r} not given")
        out = {k: str(attrs[k]) for k in self.names}
        for a in self.attributes:
            a.index(out[a.name])
        return out

    def encode(self, attrs: Mapping[str, str]) -> str:
        """Attributes -> label ('105B'); AttributeValueError naming the combination no form admits."""
        a = self.check(attrs)
        for form in self.forms:
            if self._admits(form, a):
                code = {x.name: dict(zip(x.values, x.codes or ())) for x in self.attributes}
                return "".join(p[1:] if p.startswith("=") else code[p][a[p]] for p in form.pattern)
        shown = ", ".join(f"{k}={v}" for k, v in a.items())
        raise AttributeValueError(f"no {self.label} for the combination {shown} ({self._why(a)})")

    def _why(self, a: Mapping[str, str]) -> str:
        """The closest form's first objection, for the error message."""
        best = None
        for form in self.forms:
            bad = [f"{k} must be {v}" for k, v in form.fixed.items() if a[k] != v] + \
                  [f"{k} {a[k]} not allowed" for k in form.allowed if a[k] not in form.allowed[k]]
            if best is None or len(bad) < len(best[1]):
                best = (form.name, bad)
        return f"form {best[0]!r}: {best[1][0]}" if best and best[1] else "no form"

    @cached_property
    def _regexes(self) -> tuple[tuple[Form, re.Pattern], ...]:
        out = []
        for form in self.forms:
            parts = []
            for p in form.pattern:
                if p.startswith("="):
                    parts.append(re.escape(p[1:]))
                    continue
                att = self.attribute(p)
                codes = [c for v, c in zip(att.values, att.codes) if v in form.allowed[p]]
                parts.append(f"(?P<{p}>" + "|".join(re.escape(c) for c in sorted(codes, key=len, reverse=True)) + ")")
            out.append((form, re.compile("".join(parts), re.IGNORECASE)))
        return tuple(out)

    def decode(self, label: str) -> dict[str, str]:
        """Label -> attributes; AttributeValueError naming a label no form spells."""
        text = str(label).strip()
        for form, rx in self._regexes:
            m = rx.fullmatch(text)
            if m:
                out = dict(form.fixed)
                for p in form.pattern:
                    if not p.startswith("="):
                        att = self.attribute(p)
                        code = m.group(p)
                        out[p] = next(v for v, c in zip(att.values, att.codes) if c.lower() == code.lower())
                return {n: out[n] for n in self.names}
        raise AttributeValueError(f"{text!r} is not a valid {self.label} in schema {self.name} {self.version}")

    def forms_of(self, attrs: Mapping[str, str]) -> str:
        a = self.check(attrs)
        return next((f.name for f in self.forms if self._admits(f, a)), "")

    def valid(self) -> list[dict[str, str]]:
        """Every attribute combination some form admits (first form wins), in form then value order."""
        out, seen = [], set()
        for form in self.forms:
            free = [n for n in self.names if n not in form.fixed]
            for combo in itertools.product(*(form.allowed[n] for n in free)):
                a = dict(form.fixed) | dict(zip(free, combo))
                key = tuple(a[n] for n in self.names)
                if key not in seen and self.forms_of(a) == form.name:
                    seen.add(key)
                    out.append({n: a[n] for n in self.names})
        return out

    def labels(self) -> list[str]:
        return [self.encode(a) for a in self.valid()]


def _fail(source, msg: str):
    raise SchemaError(f"invalid attribute schema: {msg}", path=source)


def _strings(v, what: str, source) -> tuple[str, ...]:
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        _fail(source, f"{what} must be a non-empty list of strings")
    if len(set(v)) != len(v):
        _fail(source, f"{what} lists a value twice")
    return tuple(v)


def parse_schema(doc: Mapping, source: str | Path = "<memory>") -> Schema:
    """A Schema from a parsed TOML document; SchemaError naming the first problem."""
    for key in ("name", "version", "label"):
        if not isinstance(doc.get(key), str) or not doc[key]:
            _fail(source, f"'{key}' must be a non-empty string")
    atts = []
    for i, a in enumerate(doc.get("attributes") or []):
        if not isinstance(a, dict) or not isinstance(a.get("name"), str):
            _fail(source, f"attribute {i + 1} has no name")
        values = _strings(a.get("values"), f"attribute {a['name']!r} values", source)
        codes = None
        if "codes" in a:
            codes = tuple(a["codes"]) if isinstance(a["codes"], list) else None
            if codes is None or len(codes) != len(values) or not all(isinstance(c, str) for c in codes):
                _fail(source, f"attribute {a['name']!r} needs one code (string) per value")
        atts.append(Attribute(a["name"], values, codes))
    if not atts:
        _fail(source, "no attributes")
    by = {a.name: a for a in atts}
    if len(by) != len(atts):
        _fail(source, "an attribute is declared twice")
    forms = []
    for i, f in enumerate(doc.get("forms") or []):
        name = f.get("name") if isinstance(f, dict) else None
        if not isinstance(name, str):
            _fail(source, f"form {i + 1} has no name")
        pattern = _strings(f.get("pattern"), f"form {name!r} pattern", source) if f.get("pattern") else _fail(
            source, f"form {name!r} has no pattern")
        fixed = {str(k): v for k, v in (f.get("fixed") or {}).items()}
        allowed_doc = f.get("allowed") or {}
        for k in list(fixed) + list(allowed_doc) + [p for p in pattern if not p.startswith("=")]:
            if k not in by:
                _fail(source, f"form {name!r} names unknown attribute {k!r}")
        for k, v in fixed.items():
            if not isinstance(v, str) or v not in by[k].values:
                _fail(source, f"form {name!r} fixes {k} to unknown value {v!r}")
        spelled = [p for p in pattern if not p.startswith("=")]
        for k in spelled:
            if by[k].codes is None:
                _fail(source, f"form {name!r} spells {k!r}, which has no codes")
            if len(set(by[k].codes)) != len(by[k].codes):
                _fail(source, f"attribute {k!r} has two values with one code")
            if k in fixed:
                _fail(source, f"form {name!r} both spells and fixes {k!r}")
        undetermined = [n for n in by if n not in fixed and n not in spelled]
        if undetermined:
            _fail(source, f"form {name!r} leaves attribute {undetermined[0]!r} undetermined")
        allowed = {}
        for k in spelled:
            vals = _strings(allowed_doc[k], f"form {name!r} allowed {k}", source) if k in allowed_doc else by[k].values
            bad = [v for v in vals if v not in by[k].values]
            if bad:
                _fail(source, f"form {name!r} allows unknown {k} {bad[0]!r}")
            allowed[k] = vals
        forms.append(Form(name, pattern, allowed, fixed))
    if not forms:
        _fail(source, "no forms")
    schema = Schema(doc["name"], doc["version"], doc["label"], tuple(atts), tuple(forms), str(source))
    seen: dict[str, dict] = {}
    code = {x.name: dict(zip(x.values, x.codes or ())) for x in atts}
    for form in forms:   # one label, one meaning: every spelling any form can make, against all others
        free = [n for n in by if n not in form.fixed]
        for combo in itertools.product(*(form.allowed[n] for n in free)):
            a = dict(form.fixed) | dict(zip(free, combo))
            lab = "".join(p[1:] if p.startswith("=") else code[p][a[p]] for p in form.pattern).lower()
            if lab in seen and seen[lab] != a:
                _fail(source, f"label {lab!r} is spelled by two attribute sets ({seen[lab]} and {a})")
            seen[lab] = a
    return schema


def available_schemas() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in SCHEMA_DIR.glob("*.toml")))


def load_schema(name_or_path: str | Path) -> Schema:
    """A packaged schema by sport name ('diving') or a schema file path; validated."""
    text = str(name_or_path)
    path = Path(text) if text.endswith(".toml") or "/" in text else SCHEMA_DIR / f"{text}.toml"
    if not path.is_file():
        if path.parent == SCHEMA_DIR:
            raise MissingFileError(f"no attribute schema for {text!r} (have {', '.join(available_schemas())})")
        raise MissingFileError("attribute schema not found", path=path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SchemaError(f"not a readable TOML schema ({' '.join(str(exc).split())})", path=path) from None
    return parse_schema(doc, path)
