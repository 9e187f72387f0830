"""Default locations of the lab store and the prior registry (overridable by environment variables), and the
one way a free text (a folder or file name) becomes a name part (`slug`)."""
from __future__ import annotations

import os
import re
from pathlib import Path

_SLUG = re.compile(r"[^A-Za-z0-9._-]+")


def slug(text: str, fallback: str = "x") -> str:
    """`text` as a file/id name part: each run of characters other than letters, digits, '.', '_', '-' becomes
    one '-', leading and trailing '-' and '.' are dropped; `fallback` when nothing is left."""
    return _SLUG.sub("-", str(text)).strip("-.") or fallback


def _user_data_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME")
    return Path(base) if base else Path.home() / ".local" / "share"


def default_store_dir() -> Path:
    """`$SPORTSCAP_STORE`, else `<user data dir>/sportscap/store`."""
    env = os.environ.get("SPORTSCAP_STORE")
    return Path(env) if env else _user_data_dir() / "sportscap" / "store"


def default_registry_dir() -> Path:
    """`$SPORTSCAP_REGISTRY`, else `<user data dir>/sportscap/registry`."""
    env = os.environ.get("SPORTSCAP_REGISTRY")
    return Path(env) if env else _user_data_dir() / "sportscap" / "registry"


def default_cache_dir() -> Path:
    """`$SPORTSCAP_CACHE`, else `$XDG_CACHE_HOME/sportscap` (or `~/.cache/sportscap`): priors pulled from a
    registry URL, kept by content digest so a trainer works offline afterwards."""
    env = os.environ.get("SPORTSCAP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "sportscap"
