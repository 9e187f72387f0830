"""Foundation shared by every stage: the version, user-error types and atomic file writes.

`core` imports nothing from the pipeline stages; every stage may import it.
"""
from core.errors import SportscapError, UserInputError, MissingFileError, NotFoundError
from core.atomic import atomic_path, atomic_write, atomic_write_bytes, atomic_write_text
from core.paths import default_store_dir, default_registry_dir
from core.version import __version__, STAGES

__all__ = [
    "SportscapError",
    "UserInputError",
    "MissingFileError",
    "NotFoundError",
    "atomic_path",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "default_store_dir",
    "default_registry_dir",
    "__version__",
    "STAGES",
]
