"""The package's structure: one-way imports along the report's parts, no cycles, modules of
readable size, each with a summary line and ``__all__``, every error a `QuadmodelError`."""

import ast
import importlib
import inspect
from pathlib import Path

import pytest

import quadmodel
from quadmodel.errors import QuadmodelError

ROOT = Path(quadmodel.__file__).resolve().parent
MODULES = sorted(p for p in ROOT.rglob("*.py") if "templates" not in p.parts)

#: Layers, lowest first: a module may import its own layer and the layers below it. The
#: synthetic flights of ch. 4 (identification) are flown with the simulator, so
#: identification sits above simulation; `plotting` (the figure style) sits on the model.
#: `files` (atomic writes, strict JSON, owned output folders) is bottom layer: any layer may
#: write a file, and it needs only the standard library and `errors`.
#: `diagrams` draws the block diagrams from the model's and the controllers' names and sizes,
#: so it sits just above control; nothing in the package imports it.
#: Modules not named here are the workbook layer (scorecard, report, export, command line).
#: The studies (campaigns, fits, Monte Carlo runs) sit above the simulator they fly (the
#: loop, the plant additions, the platform, the metrics, the landing logic, the estimators):
#: the simulator imports no study.
LAYERS = {"quadmodel.errors": 0, "quadmodel.memo": 0, "quadmodel.published": 0,
          "quadmodel.files": 0,
          "quadmodel.model": 1,
          "quadmodel.plotting": 1.5, "quadmodel.control": 2, "quadmodel.diagrams": 2.5, "quadmodel.simulation": 3,
          "quadmodel.studies": 3.5,
          "quadmodel.identification": 4}
WORKBOOK = 5
MAX_LINES = 650


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(name: str) -> float:
    for prefix, rank in LAYERS.items():
        if name == prefix or name.startswith(prefix + "."):
            return rank
    return WORKBOOK


def imported_modules(path: Path) -> set[str]:
    """Every quadmodel module `path` imports, at module level or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] != "quadmodel":
                continue
            for alias in node.names:
                candidate = f"{node.module}.{alias.name}"
                found.add(candidate if (ROOT.parent / (candidate.replace(".", "/") + ".py"))
                          .exists() else node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "quadmodel"}
    return found - {"quadmodel"}


GRAPH = {module_name(p): imported_modules(p) for p in MODULES}


def test_the_layer_rule_catches_an_upward_import():
    assert layer("quadmodel.model.linear") < layer("quadmodel.control.lq")
    assert layer("quadmodel.scorecard") == WORKBOOK
    assert layer("quadmodel.identification.sysid") > layer("quadmodel.simulation.simulate")
    assert layer("quadmodel.simulation.estimators") < layer("quadmodel.studies.campaign")


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_imports_run_one_way(name):
    upward = sorted(m for m in GRAPH[name] if layer(m) > layer(name))
    assert not upward, f"{name} (layer {layer(name)}) imports higher layers: {upward}"


def test_no_import_cycles():
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(GRAPH.get(node, ())):
            if state.get(nxt) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack + [node, nxt]))
            if nxt in GRAPH and not state.get(nxt):
                visit(nxt, stack + [node])
        state[node] = 2

    for node in sorted(GRAPH):
        if not state.get(node):
            visit(node, [])


@pytest.mark.parametrize("path", MODULES, ids=lambda p: module_name(p))
def test_module_is_readable(path):
    lines = path.read_text().count("\n")
    assert lines <= MAX_LINES, f"{path.name}: {lines} lines; split it along its concepts"
    tree = ast.parse(path.read_text())
    doc = ast.get_docstring(tree)
    assert doc and doc.strip().splitlines()[0].strip(), f"{path.name}: no summary line"


@pytest.mark.parametrize("name", sorted(n for n in GRAPH if not n.endswith("__main__")))
def test_all_names_exist(name):
    module = importlib.import_module(name)
    if name in {"quadmodel"} or module.__file__.endswith("__init__.py"):
        return
    assert hasattr(module, "__all__"), f"{name} has no __all__"
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"


def test_every_package_error_is_a_quadmodel_error():
    errors = []
    for name in GRAPH:
        module = importlib.import_module(name)
        for obj_name, obj in vars(module).items():
            if (inspect.isclass(obj) and issubclass(obj, Exception)
                    and obj.__module__ == name):
                errors.append(obj)
    assert len(errors) >= 15
    stray = [e.__qualname__ for e in errors if not issubclass(e, QuadmodelError)]
    assert not stray, f"errors outside the QuadmodelError family: {stray}"


def test_every_memo_is_the_package_one():
    # One memo mechanism (quadmodel.memo): no module memoises with functools directly.
    direct = []
    for path in MODULES:
        if module_name(path) == "quadmodel.memo":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.ImportFrom)
                     and node.module == "functools" else [])
            attr = (node.attr if isinstance(node, ast.Attribute)
                    and isinstance(node.value, ast.Name) and node.value.id == "functools"
                    else None)
            if {"lru_cache", "cache"} & set(names) or attr in ("lru_cache", "cache"):
                direct.append(module_name(path))
    assert direct == []
