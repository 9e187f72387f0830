"""The layout rule: a later stage may import an earlier one (and body/, core/), never the reverse.

Checked statically over every module's import statements, so a violation fails before it bites.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Allowed imports per package: everything earlier in the list. The stages in data-path order (DESIGN.md);
# `reports` (renders what the stages made) sits after the stages it reads; `simulate` (simulated sessions)
# just before `pipeline` (the demo end to end), so no product stage can import the simulator.
ORDER = ["core", "body", "capture", "mocap_ingest", "fit", "priors", "pairs", "trainer", "reports", "simulate",
         "pipeline"]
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
