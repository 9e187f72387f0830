"""The layout rule: a later stage may import an earlier one (and body/, core/), never the reverse.

Checked statically over every module's import statements, so a violation fails before it bites.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Allowed imports per package: everything earlier in the list. The stages in data-path order (docs/architecture.md,
# which with the README states this same list: test_docs_state_the_same_order);
# `parsing` (action parsing: motions -> attributes and labels) reads what the trainer and the fitter make;
# `reports` (renders what the stages made) sits after the stages it reads; `simulate` (simulated sessions)
# just before `pipeline` (the demo end to end), so no product stage can import the simulator (the simulator
# may read parsing's attribute schemas to generate dives from them).
ORDER = ["core", "body", "capture", "mocap_ingest", "fit", "priors", "pairs", "trainer", "parsing", "reports",
         "simulate", "pipeline"]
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


# Earlier stages a later one still may not reach: the trainer sees captured data only as `pairs` files.
NOT_IMPORTED = {"trainer": {"capture"}}


def test_the_trainer_reaches_captures_only_through_pairs():
    problems = [f"{path.relative_to(REPO)} imports {sorted(bad)}"
                for pkg, banned in NOT_IMPORTED.items() for path in sorted((REPO / pkg).rglob("*.py"))
                if (bad := imported_top_levels(path) & banned)]
    assert not problems, "the trainer must read captures through pairs/:\n" + "\n".join(problems)


def project_modules() -> dict[str, Path]:
    """Dotted name -> file of every project module (a package is its __init__.py)."""
    mods = {".".join(f.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__"): f
            for pkg in sorted(PROJECT - {"cli"}) for f in (REPO / pkg).rglob("*.py")}
    return mods | {"cli": REPO / "cli.py"}


def import_edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> project modules it imports, anywhere in the file (lazy imports in functions count: they
    are the ones that hide a cycle). `from p import x` is an edge to p.x when that is a module, else to p;
    a module's import of its own package is no edge (the package is always imported first)."""
    edges: dict[str, set[str]] = {}
    for m, f in mods.items():
        here = m if f.name == "__init__.py" else m.rpartition(".")[0]
        s: set[str] = set()
        for n in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(n, ast.Import):
                s |= {a.name for a in n.names if a.name in mods}
            elif isinstance(n, ast.ImportFrom):
                base = n.module or ""
                if n.level:  # relative: from the module's package, one level up per extra dot
                    up = here.split(".")[: len(here.split(".")) - (n.level - 1)]
                    base = ".".join(up + ([n.module] if n.module else []))
                subs = {f"{base}.{a.name}" for a in n.names} & mods.keys()
                s |= subs if len(subs) == len(n.names) else subs | ({base} & mods.keys())
        edges[m] = {w for w in s if w != m and not m.startswith(w + ".")}
    return edges


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative: deep import chains do not hit the recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(sorted(comp))
    return out


def test_cycle_finder_finds_cycles():
    # The checker itself: a 3-cycle, a 2-cycle through a package and an acyclic tail.
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "p": {"p.x"}, "p.x": {"q"}, "q": {"p"}}
    comps = sorted(c for c in strongly_connected(edges) if len(c) > 1)
    assert comps == [["a", "b", "c"], ["p", "p.x", "q"]]
    assert not [c for c in strongly_connected({"a": {"b"}, "b": set()}) if len(c) > 1]


def test_no_import_cycle():
    edges = import_edges(project_modules())
    cycles = [c for c in strongly_connected(edges) if len(c) > 1]
    lines = [" <-> ".join(c) + ": " + "; ".join(f"{m} imports {sorted(edges[m] & set(c))}" for m in c)
             for c in cycles]
    assert not cycles, "import cycles (split the shared part into a module both import):\n" + "\n".join(lines)


def test_import_edges_reads_every_kind_of_import(tmp_path):
    files = {"p": "p/__init__.py", "p.x": "p/x.py", "p.y": "p/y.py", "q": "q.py"}
    src = {"p": "from p import x\n",                       # a package importing its module: edge
           "p.x": "from p import y, helper\nimport q\n",   # a name from p: edge to p too (own package: none)
           "p.y": "def f():\n    from . import x\n",       # lazy and relative
           "q": "from p.y import f\n"}
    for m, rel in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(src[m])
    edges = import_edges({m: tmp_path / rel for m, rel in files.items()})
    assert edges == {"p": {"p.x"}, "p.x": {"p.y", "q"}, "p.y": {"p.x"}, "q": {"p.y"}}


def stated_order(text: str) -> list[str]:
    """The stage order a document states: the backticked list on its line that starts with `core, body`."""
    for line in text.splitlines():
        start = line.find("`core, body,")
        if start >= 0:
            return [s.strip() for s in line[start + 1:line.index("`", start + 1)].split(",")]
    return []


def test_docs_state_the_same_order():
    # The README's layout rule and docs/architecture.md draw the picture this test enforces: keep them in step.
    for doc in ("README.md", "docs/architecture.md"):
        assert stated_order((REPO / doc).read_text()) == ORDER, f"{doc} states another stage order than ORDER"
