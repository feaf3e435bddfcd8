"""Every chapter notebook executes top to bottom from a clean kernel, and is committed
without outputs."""

import re
import subprocess
from pathlib import Path
from types import SimpleNamespace

import nbformat
import pytest

from quadmodel import report_execution

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def as_staged(path: Path) -> str:
    """The notebook's text as `git add` would stage it: through the nbstripout clean filter
    when this clone has it (`make nbstripout`, which `make lab` runs; so a notebook that
    JupyterLab autosaved with outputs still commits clean), else the file as it is."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        except FileNotFoundError:  # no git: a source tree outside a clone
            return subprocess.CompletedProcess(args, 1, "", "")

    attr = git("check-attr", "filter", "--", str(path.relative_to(ROOT)))
    clean = git("config", "--get", "filter.nbstripout.clean")
    if (attr.returncode == 0 and attr.stdout.strip().endswith(": nbstripout")
            and clean.returncode == 0 and clean.stdout.strip()):
        # git runs a clean filter through the shell, at the top of the work tree
        return subprocess.run(clean.stdout.strip(), shell=True, cwd=ROOT, check=True,
                              input=path.read_text(encoding="utf-8"), capture_output=True,
                              text=True).stdout
    return path.read_text(encoding="utf-8")


def test_there_is_a_notebook_per_covered_chapter():
    names = {p.name.split("-")[0] for p in NOTEBOOKS}
    assert {"03", "05", "06", "07", "08", "A"} <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.reads(as_staged(path), as_version=4)
    dirty = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not dirty, (
        f"{path.name}: cells {dirty} carry outputs; clear them before committing "
        f"(.venv/bin/jupyter nbconvert --clear-output --inplace notebooks/{path.name}), or run "
        "`make nbstripout` once (`make lab` does) so that git strips them when staging")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path):
    executed = report_execution.execute_notebook(path, timeout=300)
    errors = [o for c in executed.cells if c.cell_type == "code"
              for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    # paths, timings, progress bars, missing-file notices (the report build refuses them)
    assert report_execution.build_leftovers(executed) == []
    split = split_tables(executed)
    assert not split, (
        f"{path.name}: tables wider than the PDF line at 8 pt, split into column groups: "
        + "; ".join(split) + ". Reflow them at the source: a meaningful index, fewer or "
        "shorter columns with units in brackets, a transpose, or two tables")


# The caption the kernel start-up file (templates/kernel_startup.py) writes under each column
# group of a DataFrame too wide for the PDF line: "columns 1--6 of 8".
COLUMN_GROUP = re.compile(r"\\centering\{\\footnotesize columns \d+(?:--\d+)? of \d+")


def split_tables(executed) -> list[str]:
    """Code cells whose LaTeX output is a table split into column groups, e.g.
    "cell 18 (`interp`), output 1: columns 1--4 of 5" (cells and outputs counted from 1, as
    Jupyter counts cells; the cell is named by its last line)."""
    found = []
    for index, cell in enumerate(executed.cells):
        if cell.cell_type != "code":
            continue
        for number, output in enumerate(cell.get("outputs", []), 1):
            latex = output.get("data", {}).get("text/latex", "")
            latex = "".join(latex) if isinstance(latex, list) else latex
            groups = [m.group(0).rsplit(" ", 4)[1:] for m in COLUMN_GROUP.finditer(latex)]
            if groups:
                last = (cell.source.strip().splitlines() or [""])[-1][:60]
                found.append(f"cell {index + 1} (`{last}`), output {number}: "
                             + ", ".join(" ".join(g) for g in groups))
    return found


def test_split_tables_finds_the_column_group_caption():
    """The check above reads the caption as the start-up file writes it: a table too wide for
    the line is found (naming its cell), one that fits is not."""
    pd = pytest.importorskip("pandas")
    formatters = pytest.importorskip("IPython.core.formatters")
    # the start-up file needs only these of the kernel's shell (no backend switch here)
    shell = SimpleNamespace(run_line_magic=lambda *args: None,
                            events=SimpleNamespace(register=lambda *args: None),
                            display_formatter=formatters.DisplayFormatter())
    options = ("display.max_columns", "display.max_colwidth", "display.max_rows",
               "display.min_rows")
    # it sets display options: restore this process's afterwards
    with pd.option_context(*[x for o in options for x in (o, pd.get_option(o))]):
        exec(report_execution.KERNEL_STARTUP.read_text(encoding="utf-8"),
             {"get_ipython": lambda: shell})
        latex = shell.display_formatter.formatters["text/latex"]
        wide = pd.DataFrame([[1.234567] * 30], columns=[f"column number {j}" for j in range(30)])
        narrow = pd.DataFrame({"a [m]": [1.0, 2.0]})
        cells = [nbformat.v4.new_markdown_cell("text")] + [
            nbformat.v4.new_code_cell(source, outputs=[nbformat.v4.new_output(
                "execute_result", {"text/latex": latex(df)}, execution_count=k)])
            for k, (source, df) in enumerate((("narrow", narrow), ("x = 1\nwide", wide)), 1)]
    nb = nbformat.v4.new_notebook(cells=cells)
    found = split_tables(nb)
    assert len(found) == 1 and found[0].startswith("cell 3 (`wide`), output 1: columns 1--")
    assert found[0].endswith(" of 30")
