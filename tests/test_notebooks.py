"""Every chapter notebook executes top to bottom from a clean kernel, and is committed
without outputs."""

from pathlib import Path

import nbformat
import pytest

from quadmodel import report_execution

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def test_there_is_a_notebook_per_covered_chapter():
    names = {p.name.split("-")[0] for p in NOTEBOOKS}
    assert {"03", "05", "06", "07", "08", "A"} <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not dirty, f"{path.name}: cells {dirty} carry outputs; clear them before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path):
    executed = report_execution.execute_notebook(path, timeout=300)
    errors = [o for c in executed.cells if c.cell_type == "code"
              for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    # paths, timings, progress bars, missing-file notices (the report build refuses them)
    assert report_execution.build_leftovers(executed) == []
