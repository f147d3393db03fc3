"""The package's import graph: no circle between modules, no arrow from a lower layer to a higher one.

Every ``import teleskill.X`` / ``from teleskill.X import`` is an arrow, lazy ones inside functions
included (only ``if TYPE_CHECKING:`` blocks are left out: they never run). The layers are written in
``docs/architecture.md``; command-line modules (``cli``) are the entry points on top and may import
anything, but nothing imports them.
"""

from __future__ import annotations

import ast
from pathlib import Path

import teleskill

ROOT = Path(teleskill.__file__).parent

#: lowest first; a module may import its own layer's modules and those of lower layers.
LAYERS: list[set[str]] = [
    {"teleskill", "errors", "spaces", "config", "registry", "jsonio"},
    {"geometry", "kinematics", "parallel"},
    {"constraints"},
    {"robots", "devices", "cameras", "workcell_config", "protocols"},
    {"data"},
    {"teleop"},
    {"sim"},
    {"operator", "skills"},
    {"inference"},
    {"autonomy"},
    {"evaluation"},
    {"console", "demo", "doctor"},
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_entry_point(mod: str) -> bool:
    return mod.split(".")[-1] in ("cli", "demo_cli", "__main__")


def imports(path: Path) -> set[str]:
    """The teleskill modules ``path`` imports (outside ``if TYPE_CHECKING:``)."""
    tree = ast.parse(path.read_text())
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for b in node.body for n in ast.walk(b))
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("teleskill"):
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                out.add(full if _exists(full) else node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("teleskill"))
    return out


def _exists(mod: str) -> bool:
    rel = Path(*mod.split(".")[1:])
    return (ROOT / rel).with_suffix(".py").exists() or (ROOT / rel / "__init__.py").exists()


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports(p) for p in sorted(ROOT.rglob("*.py"))}


def group(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else "teleskill"


#: arrows known to point the wrong way, each with the work that removes it (keep this list empty).
KNOWN: dict[str, str] = {}


#: what the package root imports to register plugins on ``import teleskill`` (the Gymnasium ids, as Gymnasium
#: plugin packages do): the one arrow from layer 0 upward, to a module that only registers names.
ROOT_HOOKS = {"teleskill.sim.gym_ids"}


def upward_arrows(g: dict[str, set[str]]) -> list[str]:
    bad = []
    for src, targets in g.items():
        for dst in targets:
            if src == "teleskill" and dst in ROOT_HOOKS:
                continue
            if is_entry_point(dst) and not is_entry_point(src):
                bad.append(f"{src} -> {dst} (imports a command-line module)")
            if is_entry_point(src) or group(src) == group(dst):
                continue
            a, b = RANK.get(group(src)), RANK.get(group(dst))
            if a is None or b is None:
                bad.append(f"{src} -> {dst} (package not in LAYERS: add it to the layer it belongs to)")
            elif b > a and f"{src} -> {dst}" not in KNOWN:
                bad.append(f"{src} -> {dst} (layer {a} imports layer {b})")
    return sorted(set(bad))


def circles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (package ``__init__`` re-exports aside)."""
    packages = {m for m in g if (ROOT / Path(*m.split(".")[1:]) / "__init__.py").exists()}
    nodes = [m for m in g if m not in packages]
    edges = {m: [t for t in g[m] if t in g and t not in packages] for m in nodes}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in nodes:
        if v not in index:
            visit(v)
    return found


def test_no_import_circles():
    assert circles(graph()) == []


def test_no_upward_imports():
    assert upward_arrows(graph()) == []


def test_the_checks_can_fail():
    """A made-up graph with a circle and an upward arrow is caught by both checks."""
    g = {"teleskill.data.a": {"teleskill.data.b"}, "teleskill.data.b": {"teleskill.data.a", "teleskill.sim.c"},
         "teleskill.sim.c": set()}
    assert circles(g) == [["teleskill.data.a", "teleskill.data.b"]]
    assert upward_arrows(g) == ["teleskill.data.b -> teleskill.sim.c (layer 4 imports layer 6)"]
