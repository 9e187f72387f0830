"""The layout rule: a later stage may import an earlier one (and body/, core/), never the reverse.

Checked statically over every module's import statements, so a violation fails before it bites.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Allowed imports per package: everything earlier in the list. `reports` (renders what the stages made)
# and `pipeline` (the main job end to end) sit after the stages they read.
ORDER = ["core", "body", "capture", "mocap_ingest", "priors", "trainer", "reports", "pipeline"]
PROJECT = set(ORDER) | {"cli", "commands"}


def imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & PROJECT


def test_no_stage_imports_a_later_stage_or_the_cli():
    problems = []
    for i, pkg in enumerate(ORDER):
        allowed = set(ORDER[: i + 1])
        for path in sorted((REPO / pkg).rglob("*.py")):
            bad = imported_top_levels(path) - allowed
            if bad:
                problems.append(f"{path.relative_to(REPO)} imports {sorted(bad)}")
    assert not problems, "layout rule broken:\n" + "\n".join(problems)
