"""Write body/data/layouts/<set>.json: the standard marker layouts placed on the built-in default model.

Runs in the project venv (after scripts/make_default_body_model.py); `make default-body-model` runs both.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from body import load_body_arrays  # noqa: E402
from body.markers import available_layouts, derive_layout, save_layout  # noqa: E402
from body.markers.layouts import LAYOUT_DIR  # noqa: E402


def main() -> int:
    arrays = load_body_arrays("default")
    LAYOUT_DIR.mkdir(parents=True, exist_ok=True)
    for name in available_layouts():
        layout = derive_layout(arrays, name)
        path = save_layout(layout, LAYOUT_DIR / f"{name}.json")
        print(f"{path}: {len(layout)} markers on {layout.model_id} ({layout.model_digest[:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
