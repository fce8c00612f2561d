"""The library's layout drawn from its code: every unit (a module of ``src/mbpge`` or one of its
packages), its layer, its modules, and who imports whom, read with :mod:`ast` from the source.

``LAYERS`` is the architecture as intended, bottom first; :func:`upward_imports` lists every
import that points up a layer (``tests/test_architecture.py`` fails on any, and on a unit no
layer names). ``python -m project.architecture`` (``make architecture``) writes the generated
block of ``docs/architecture.md``: a Mermaid drawing of the units and their imports, and a
table of what each layer holds.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "mbpge"
DOC = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- architecture:generated -->", "<!-- /architecture -->"

LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundations", ("errors", "config", "hardware", "checkpoint")),
    ("parts", ("tasks/", "models/", "data", "nets", "callbacks")),
    ("engines", ("collect", "imagine")),
    ("algorithms", ("algorithms/",)),
    ("running", ("running/",)),
    ("reporting", ("reporting/",)),
    ("workflows", ("workflows/",)),
    ("entry points", ("cli", "main", "configdoc", "__init__")),
)
"""Bottom first: a unit may import its own layer's units and any below, never one above."""


@dataclass
class Unit:
    """A module of ``src/mbpge`` (``"imagine"``) or a package (``"running/"``), its modules'
    names, and the units it imports (no sizes: the drawing changes only with the structure)."""

    name: str
    modules: list[str] = field(default_factory=list)
    imports: set[str] = field(default_factory=set)


def unit_of(module: str, package: Path = PACKAGE) -> str:
    """``mbpge.running.spec`` -> ``running/``, ``mbpge.imagine`` -> ``imagine``, ``mbpge`` ->
    ``__init__``."""
    parts = module.split(".")[1:]
    if not parts:
        return "__init__"
    return parts[0] + "/" if (package / parts[0]).is_dir() else parts[0]


def imported(tree: ast.AST) -> set[str]:
    """The ``mbpge`` modules a parsed file imports (at any depth: lazy imports count)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m == "mbpge" or m.startswith("mbpge.")}


def read_units(package: Path = PACKAGE) -> dict[str, Unit]:
    """Every unit of the package, read from its source files."""
    units: dict[str, Unit] = {}
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        name = unit_of(module, package)
        u = units.setdefault(name, Unit(name))
        if name.endswith("/") and module.count(".") > 1:  # a package's modules, not itself
            u.modules.append(module.split(".")[-1] + ("/" if path.stem == "__init__" else ""))
        tree = ast.parse(path.read_text())
        u.imports |= {unit_of(m, package) for m in imported(tree)} - {name}
    return units


def layer_of() -> dict[str, int]:
    return {u: i for i, (_, names) in enumerate(LAYERS) for u in names}


def unplaced(units: dict[str, Unit]) -> list[str]:
    """Units that no layer names (a new package must be placed), and named units that are gone."""
    known = layer_of()
    return sorted(set(units) ^ set(known))


def upward_imports(units: dict[str, Unit]) -> list[str]:
    """``a -> b`` for every import of a unit from a layer above its own."""
    level = layer_of()
    return sorted(
        f"{u.name} -> {t}"
        for u in units.values()
        for t in u.imports
        if u.name in level and t in level and level[t] > level[u.name]
    )


def node_id(name: str) -> str:
    return name.strip("/_") or "init"


def drawing(units: dict[str, Unit]) -> str:
    """The generated block: a Mermaid flowchart (one box per layer, top layer first; an arrow
    for each import between units) and a table of the layers."""
    lines = [BEGIN, "", "```mermaid", "flowchart TB"]
    for i, (title, names) in reversed(list(enumerate(LAYERS))):
        lines.append(f'  subgraph L{i}["{i}. {title}"]')
        for n in names:
            if n in units:
                lines.append(f'    {node_id(n)}["{n}"]')
        lines.append("  end")
    for u in sorted(units.values(), key=lambda u: u.name):
        for t in sorted(u.imports):
            lines.append(f"  {node_id(u.name)} --> {node_id(t)}")
    lines += ["```", "", "| layer | unit | modules |", "|---|---|---|"]
    for i, (title, names) in enumerate(LAYERS):
        for n in names:
            if n in units:
                mods = ", ".join(sorted(units[n].modules)) if n.endswith("/") else ""
                lines.append(f"| {i}. {title} | `{n}` | {mods} |")
    lines += ["", END]
    return "\n".join(lines)


def with_drawing(doc: str, block: str) -> str:
    """``doc`` with its generated block replaced by ``block``."""
    if BEGIN not in doc or END not in doc:
        raise ValueError(f"{DOC} has no {BEGIN} ... {END} block")
    head, rest = doc.split(BEGIN, 1)
    return head + block + rest.split(END, 1)[1]


def main(argv: list[str] | None = None) -> int:
    units = read_units()
    problems = [f"unplaced unit {u}" for u in unplaced(units)] + [
        f"upward import {e}" for e in upward_imports(units)
    ]
    if problems:
        print("error: " + "; ".join(problems), file=sys.stderr)
        return 2
    DOC.write_text(with_drawing(DOC.read_text(), drawing(units)))
    print(f"written: {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
