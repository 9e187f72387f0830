"""Default locations of the lab store and the prior registry (overridable by environment variables)."""
from __future__ import annotations

import os
from pathlib import Path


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
