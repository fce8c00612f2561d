"""The library's layers (``project/architecture.py``, drawn in ``docs/architecture.md``): every
import points down, every unit has a layer, the drawing is what the code makes, and no
signature or module outgrows what a reader holds in mind (issues 41, 51)."""

import ast
from pathlib import Path

from project import architecture
from project.architecture import (
    DOC,
    drawing,
    read_units,
    unplaced,
    upward_imports,
    with_drawing,
)

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "mbpge"


def test_every_import_points_down_and_every_unit_has_a_layer():
    units = read_units()
    assert upward_imports(units) == []
    assert unplaced(units) == []
    assert {"running/", "reporting/", "workflows/"} <= set(units)
    assert not (SRC / "experiments").exists()  # the flat wing is gone, with no shim left


def test_an_upward_import_and_an_unplaced_unit_are_found(tmp_path):
    """A hand-made package: ``running`` importing ``reporting`` (lazily, inside a function) is
    an upward import; a package no layer names is unplaced."""
    pkg = tmp_path / "mbpge"
    for sub in ("running", "reporting", "extras"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "running" / "spec.py").write_text("def f():\n    from mbpge.reporting import x\n")
    (pkg / "reporting" / "tables.py").write_text("import mbpge.running.spec\n")
    units = read_units(pkg)
    assert upward_imports(units) == ["running/ -> reporting/"]
    assert "extras/" in unplaced(units)
    assert units["reporting/"].imports == {"running/"}
    assert units["running/"].modules == ["spec"]


def test_the_committed_drawing_is_what_the_code_makes():
    doc = DOC.read_text()
    assert with_drawing(doc, drawing(read_units())) == doc, (
        "docs/architecture.md is out of date: run `make architecture`"
    )
    assert architecture.BEGIN in doc and "flowchart TB" in doc


def signatures(path: Path):
    """(name, parameters in all, parameters a caller must give) of every public function and
    constructor: what a caller must know, ``self``/``cls`` aside; a ``**`` bag counts as one."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and (
            not node.name.startswith("_") or node.name == "__init__"
        ):
            a = node.args
            pos = [x.arg for x in (*a.posonlyargs, *a.args)]
            required = pos[: len(pos) - len(a.defaults)]
            required += [k.arg for k, d in zip(a.kwonlyargs, a.kw_defaults, strict=True)
                         if d is None]  # fmt: skip
            every = pos + [k.arg for k in a.kwonlyargs] + ["*"] * (a.vararg is not None)
            every += ["**"] * (a.kwarg is not None)
            drop = ("self", "cls")
            yield (node.name, [n for n in every if n not in drop],
                   [n for n in required if n not in drop])  # fmt: skip


def test_no_signature_asks_a_caller_for_more_than_7_values_or_offers_more_than_10():
    long = [f"{p.relative_to(ROOT)}:{name} ({len(every)} in all, {len(required)} required)"
            for p in SRC.rglob("*.py") for name, every, required in signatures(p)
            if len(every) > 10 or len(required) > 7]  # fmt: skip
    assert long == []


def test_the_signature_count_sees_constructors_and_bags(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("class A:\n    def __init__(self, a, b, *, c, d=1, **kw): ...\n")
    assert list(signatures(f)) == [("__init__", ["a", "b", "c", "d", "**"], ["a", "b", "c"])]


def test_no_module_of_running_reporting_or_workflows_is_over_400_lines():
    modules = [p for d in ("running", "reporting", "workflows") for p in (SRC / d).rglob("*.py")]
    assert len(modules) >= 20
    long = {p.name: n for p in modules if (n := len(p.read_text().splitlines())) > 400}
    assert long == {}


def test_every_test_file_is_named_in_the_architecture_page():
    tests = sorted(p.name for p in (ROOT / "tests").glob("test_*.py"))
    section = DOC.read_text().split("## Tests, by unit", 1)[1]
    assert [t for t in tests if f"`{t}`" not in section] == []
