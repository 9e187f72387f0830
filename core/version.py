"""The package version (from the installed distribution) and the pipeline stages in data-flow order."""
from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("sportscap")
except metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.1.0"

# Data-flow order; a stage may import the ones before it (and body/ and core/), never the ones after.
STAGES = ("capture", "mocap_ingest", "priors", "trainer")
