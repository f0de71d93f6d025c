"""The package's layers hold: no module imports from a layer above its own, and no two modules import each other.

Layers, low to high: base (top-level modules such as ``errors``, ``atomic``, ``params``) < ``model`` <
``control`` < ``sim`` < ``link`` < ``experiments`` < commands (``cli``, ``bench``, ``__main__``). A module may
import its own layer or lower ones. Every import counts, also one inside a function: a deferred import that
dodges an import-time cycle still ties the two modules together, so it is reported as a cycle too.

Why a test over the import graph and not import-linter: import-linter's ``layers`` contract would cover the
first half, but it is one more dependency for ``make test`` (which must also work from an existing venv,
offline), its configuration would restate the layer list in a second file, and the cycle rule here is
module-level (``sim.kernel`` <-> ``sim.vehicle`` are siblings in one layer). The walk below is ~100 lines of
``ast``, names the file and line of every offending import, and is itself tested on planted violations
(the last two tests).
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "src" / "sphere_mpc"

#: subpackage -> layer; a top-level module that is not a command is base (0)
LAYERS = {"model": 1, "control": 2, "sim": 3, "link": 4, "experiments": 5, "commands": 6}
LAYER_NAMES = {0: "base", **{v: k for k, v in LAYERS.items()}}
COMMANDS = {"cli", "benchmark", "__main__"}  # top-level modules (or packages) at the commands layer

#: cycles tolerated for now (none: any cycle fails)
KNOWN_CYCLES: set[frozenset[str]] = set()


def _modules(root: Path) -> dict[str, Path]:
    """Module name relative to the package (``""`` for the package itself, ``"sim.kernel"``) -> file."""
    out = {}
    for p in root.rglob("*.py"):
        parts = list(p.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path, pkg: str, known: set[str]) -> list[tuple[str, int]]:
    """(imported module relative to the package, line) for every import of the package in ``path``."""
    is_pkg = path.name == "__init__.py"
    here = [pkg, *name.split(".")] if name else [pkg]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here if is_pkg else here[:-1]
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod]
            # ``from . import kernel`` imports the module ``kernel``, not a name of the package
            targets += [f"{mod}.{a.name}" for a in node.names if _rel(f"{mod}.{a.name}", pkg) in known]
        for t in targets:
            rel = _rel(t, pkg)
            if rel is None:
                continue
            while rel not in known and "." in rel:  # ``import pkg.sim.kernel.X`` -> the module that exists
                rel = rel.rsplit(".", 1)[0]
            if rel in known and rel != name:
                out.append((rel, node.lineno))
    return out


def _rel(dotted: str, pkg: str) -> str | None:
    if dotted == pkg:
        return ""
    return dotted[len(pkg) + 1:] if dotted.startswith(pkg + ".") else None


def _layer(name: str) -> int:
    top = name.split(".")[0]
    if top in LAYERS:
        return LAYERS[top]
    if top in COMMANDS:
        return LAYERS["commands"]
    return 0


def check_layers(root: Path, known_cycles: set[frozenset[str]] = frozenset()) -> tuple[list[str], list[str]]:
    """(upward imports, import cycles) of the package at ``root``, each as one readable line."""
    pkg = root.name
    files = _modules(root)
    graph = {n: _imports(n, p, pkg, set(files)) for n, p in files.items()}
    upward = []
    for m, targets in sorted(graph.items()):
        if m == "":  # the package's face may re-export from any layer
            continue
        for t, line in targets:
            if t != "" and _layer(t) > _layer(m):
                upward.append(f"{files[m].relative_to(root.parent)}:{line}: {pkg}.{m} ({LAYER_NAMES[_layer(m)]}) "
                              f"imports {pkg}.{t} ({LAYER_NAMES[_layer(t)]})")

    pkgs = {n for n, p in files.items() if p.name == "__init__.py"}

    def edges(n: str):
        for t, _ in graph[n]:
            # a package's __init__ re-exports its own modules, and they may read names from it
            if (n in pkgs and t.startswith(n + ".")) or (t in pkgs and (n.startswith(t + ".") or t == "")):
                continue
            yield t

    # strongly connected components (Tarjan): every component of more than one module is a cycle
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            comps.append(comp)

    for v in sorted(files):
        if v not in index:
            visit(v)
    cycles = []
    for comp in comps:
        if len(comp) > 1 and frozenset(comp) not in known_cycles:
            where = "; ".join(f"{pkg}.{a} imports {pkg}.{b} ({files[a].relative_to(root.parent)}:{line})"
                              for a in sorted(comp) for b, line in graph[a] if b in comp and b in set(edges(a)))
            cycles.append(f"cycle {' <-> '.join(f'{pkg}.{c}' for c in sorted(comp))}: {where}")
    return upward, cycles


def test_no_upward_imports():
    upward, _ = check_layers(PACKAGE_ROOT)
    assert not upward, "imports from a higher layer:\n" + "\n".join(upward)


def test_no_import_cycles():
    _, cycles = check_layers(PACKAGE_ROOT, KNOWN_CYCLES)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_walk_sees_the_real_package():
    # guards against a checker that passes because it found nothing (wrong root, every import skipped)
    files = _modules(PACKAGE_ROOT)
    assert {"errors", "params", "sim.simulate", "control.base", "cli"} <= set(files)
    deps = {t for t, _ in _imports("sim.simulate", files["sim.simulate"], "sphere_mpc", set(files))}
    assert {"control.base", "params", "sim.kernel", "sim.vehicle"} <= deps


def _plant(tmp_path: Path, sources: dict[str, str]) -> Path:
    root = tmp_path / "toypkg"
    for rel, src in sources.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(src), encoding="utf-8")
    return root


@pytest.fixture
def toy(tmp_path):
    base = {
        "__init__.py": "",
        "errors.py": "",
        "model/__init__.py": "",
        "model/plant.py": "from ..errors import *\n",
        "sim/__init__.py": "from .run import go\n",  # a face re-exporting its module: neither upward nor a cycle
        "sim/run.py": "from . import helper\nfrom ..model.plant import x\n",
        "sim/helper.py": "import toypkg.errors\n",
        "cli.py": "from .sim import go\n",
    }
    return lambda extra=None: _plant(tmp_path, {**base, **(extra or {})})


def test_checker_passes_a_clean_toy_package(toy):
    assert check_layers(toy()) == ([], [])


def test_checker_catches_a_planted_upward_import_inside_a_function(toy):
    root = toy({"model/plant.py": "def f():\n    from ..sim.run import go\n    return go\n"})
    upward, _ = check_layers(root)
    assert upward == ["toypkg/model/plant.py:2: toypkg.model.plant (model) imports toypkg.sim.run (sim)"]
    # a base module reaching for a command is upward as well
    upward, _ = check_layers(toy({"errors.py": "import toypkg.cli\n"}))
    assert len(upward) == 1 and "toypkg.errors (base) imports toypkg.cli (commands)" in upward[0]


def test_checker_catches_a_planted_deferred_cycle(toy):
    # helper imports run only when called: no ImportError at import time, still a cycle
    root = toy({"sim/helper.py": "def g():\n    from .run import go\n"})
    upward, cycles = check_layers(root)
    assert upward == []
    assert len(cycles) == 1
    assert cycles[0].startswith("cycle toypkg.sim.helper <-> toypkg.sim.run:")
    assert "toypkg/sim/helper.py:2" in cycles[0] and "toypkg/sim/run.py:1" in cycles[0]
    # and a listed known cycle is not reported
    assert check_layers(root, {frozenset({"sim.helper", "sim.run"})}) == ([], [])
