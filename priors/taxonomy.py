"""Per-sport sub-motion taxonomies: the valid labels of a sport, their aliases and event rules, with a version.

Files live in `priors/taxonomies/<sport>.toml` (or any path): `name`, `version` (semver), `submotions`
(ordered list), optional `[aliases]` (alias -> sub-motion), `[event_intervals]` (sub-motion ->
{open = events, close = events}: which C3D events open and which close it) and the older `[event_pairs]`
(sub-motion -> [open event, close event]). The format and the event rule are specified in
docs/taxonomy-format.md. Labels are compared after `normalize_submotion` (lower case, spaces/underscores -> '-').
"""
from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from priors.errors import TaxonomyError

GENERAL = "general"  # key of the space built over all bins; never a sub-motion name


def normalize_submotion(label: str) -> str:
    """'Take Off' -> 'take-off', 'take_off' -> 'take-off', ' Somersault ' -> 'somersault'."""
    return re.sub(r"[\s_]+", "-", str(label).strip().lower()).strip("-")


@dataclass(frozen=True)
class EventRule:
    """Which events (normalized labels) open a sub-motion and which close it."""

    open: tuple[str, ...] = ()
    close: tuple[str, ...] = ()


@dataclass(frozen=True)
class Taxonomy:
    """The sub-motions of one sport. `event_intervals`: sub-motion -> EventRule; `event_pairs` (the older
    spelling): sub-motion -> (open event, close event). Event names normalized. See `event_rules`."""

    name: str
    version: str
    submotions: tuple[str, ...]
    aliases: dict[str, str] = field(default_factory=dict)
    event_pairs: dict[str, tuple[str, str]] = field(default_factory=dict)
    source: str = "<memory>"
    event_intervals: dict[str, EventRule] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.submotions:
            raise TaxonomyError("taxonomy lists no sub-motions", path=self.source)
        if GENERAL in self.submotions:
            raise TaxonomyError(f"'{GENERAL}' is reserved for the space over all bins", path=self.source)
        if len(set(self.submotions)) != len(self.submotions):
            raise TaxonomyError("taxonomy lists a sub-motion twice", path=self.source)
        for target in list(self.aliases.values()) + list(self.event_pairs) + list(self.event_intervals):
            if target not in self.submotions:
                raise TaxonomyError(f"alias or event rule names '{target}', not a sub-motion "
                                    f"({', '.join(self.submotions)})", path=self.source)
        both = sorted(set(self.event_pairs) & set(self.event_intervals))
        if both:
            raise TaxonomyError(f"'{both[0]}' has both an event pair and an event interval rule; keep one",
                                path=self.source)
        opener: dict[str, str] = {}
        for label, rule in self.event_rules().items():
            for ev in rule.open:
                if opener.setdefault(ev, label) != label:
                    raise TaxonomyError(f"event '{ev}' opens both '{opener[ev]}' and '{label}'", path=self.source)

    def event_rules(self) -> dict[str, EventRule]:
        """sub-motion -> EventRule, from `[event_intervals]` and `[event_pairs]` together (taxonomy order)."""
        rules = {k: EventRule((s,), (e,)) for k, (s, e) in self.event_pairs.items()}
        rules.update(self.event_intervals)
        return {m: rules[m] for m in self.submotions if m in rules}

    def resolve(self, label: str) -> str | None:
        """Canonical sub-motion name for `label` (alias resolved), or None when it is not one."""
        norm = normalize_submotion(label)
        norm = self.aliases.get(norm, norm)
        return norm if norm in self.submotions else None

    def index(self, label: str) -> int:
        return self.submotions.index(label)

    def require(self, labels: list[str] | tuple[str, ...], where: str) -> list[str]:
        """Resolve every label or raise one TaxonomyError naming all unknown ones and `where` they came from."""
        resolved = [self.resolve(lb) for lb in labels]
        unknown = sorted({lb for lb, r in zip(labels, resolved) if r is None})
        if unknown:
            raise TaxonomyError(
                f"unknown sub-motion label(s) {', '.join(repr(u) for u in unknown)} for taxonomy "
                f"{self.name}@{self.version}", path=where,
                hint=f"valid: {', '.join(self.submotions)}; add an alias to the taxonomy file if it is a synonym")
        return resolved  # type: ignore[return-value]


def _from_mapping(data: dict, source: str) -> Taxonomy:
    try:
        name = str(data["name"])
        version = str(data["version"])
        subs = tuple(normalize_submotion(s) for s in data["submotions"])
    except (KeyError, TypeError) as exc:
        raise TaxonomyError(f"taxonomy file lacks {exc}; it needs name, version and submotions", path=source)
    aliases = {normalize_submotion(k): normalize_submotion(v) for k, v in _table(data, "aliases", source).items()}
    pairs = {}
    for label, pair in _table(data, "event_pairs", source).items():
        if not isinstance(pair, (list, tuple)) or len(pair) != 2 or not all(isinstance(e, str) for e in pair):
            raise TaxonomyError(f"event pair for '{label}' must be [start_event, end_event]", path=source)
        key = normalize_submotion(label)
        pairs[aliases.get(key, key)] = (normalize_submotion(pair[0]), normalize_submotion(pair[1]))
    intervals = {}
    for label, rule in _table(data, "event_intervals", source).items():
        key = normalize_submotion(label)
        intervals[aliases.get(key, key)] = _event_rule(label, rule, source)
    return Taxonomy(name, version, subs, aliases, pairs, source, intervals)


def _table(data: dict, key: str, source: str) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise TaxonomyError(f"[{key}] must be a table", path=source)
    return value


def _event_rule(label: str, rule, source: str) -> EventRule:
    """`{open = "start", close = ["end", "stop"]}` -> EventRule (names normalized)."""
    where = f"event interval rule for '{label}'"
    if not isinstance(rule, dict):
        raise TaxonomyError(f"{where} must be a table like {{ open = \"start\", close = \"end\" }}", path=source)
    unknown = sorted(set(rule) - {"open", "close"})
    if unknown:
        raise TaxonomyError(f"{where} has unknown key(s) {', '.join(unknown)} (it takes open and close)", path=source)
    out = {}
    for key in ("open", "close"):
        value = rule.get(key, [])
        events = [value] if isinstance(value, str) else value
        if not isinstance(events, list) or not all(isinstance(e, str) and e.strip() for e in events):
            raise TaxonomyError(f"{where}: {key} must be an event name or a list of them", path=source)
        out[key] = tuple(normalize_submotion(e) for e in events)
    if not out["open"] and not out["close"]:
        raise TaxonomyError(f"{where} names no event to open or close it", path=source)
    return EventRule(out["open"], out["close"])


MAX_TAXONOMY_BYTES = 1 << 20  # a taxonomy is a few hundred bytes; never read a device or a huge file whole


def _read_toml(path: Path) -> dict:
    if path.is_dir():
        raise TaxonomyError("is a folder, not a taxonomy .toml file",
                            hint=f"give a sport ({', '.join(builtin_taxonomies())}) or a .toml file", path=path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_TAXONOMY_BYTES + 1)
    except FileNotFoundError:
        raise TaxonomyError("taxonomy file not found", path=path) from None
    except OSError as exc:
        raise TaxonomyError(f"cannot read the taxonomy file ({exc.strerror or exc})", path=path) from None
    if len(raw) > MAX_TAXONOMY_BYTES:
        raise TaxonomyError(f"larger than {MAX_TAXONOMY_BYTES >> 20} MiB: not a taxonomy .toml file", path=path)
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise TaxonomyError("not a taxonomy .toml file (not UTF-8 text; a program or binary file?)",
                            path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise TaxonomyError(f"taxonomy file is not valid TOML: {exc}", path=path) from None


def builtin_taxonomies() -> tuple[str, ...]:
    """Names of the taxonomies shipped in `priors/taxonomies/`."""
    folder = resources.files("priors") / "taxonomies"
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def load_taxonomy(sport_or_path: str | Path) -> Taxonomy:
    """A built-in taxonomy by sport name ('diving', 'boxing', 'gymnastics') or a TOML file by path."""
    text_path = str(sport_or_path)
    if text_path.endswith(".toml") or Path(text_path).exists():
        path = Path(text_path)
        return _from_mapping(_read_toml(path), str(path))
    sport = normalize_submotion(text_path)
    res = resources.files("priors") / "taxonomies" / f"{sport}.toml"
    if not res.is_file():
        raise TaxonomyError(f"no taxonomy for sport '{sport_or_path}'",
                            hint=f"built in: {', '.join(builtin_taxonomies())}; or pass a .toml file")
    return _from_mapping(tomllib.loads(res.read_text(encoding="utf-8")), f"priors/taxonomies/{sport}.toml")


__all__ = ["GENERAL", "EventRule", "Taxonomy", "normalize_submotion", "load_taxonomy", "builtin_taxonomies"]
