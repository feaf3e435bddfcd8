"""A clean build: notebooks print nothing about the build (paths, wall-clock timings,
progress bars, missing-file notices), checked statically on the committed code and, through
`report_execution.build_leftovers`, on executed outputs."""

import ast
import re
from pathlib import Path

import nbformat
import pytest

from quadmodel import report_execution
from quadmodel.report_chapters import ReportError
from quadmodel.report_execution import NotebookLeftoversError, build_leftovers

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))

# Functions that return a path: a cell ending on one of these displays PosixPath('/...').
PATH_RETURNING = {"save", "save_figure", "figure_path", "Path", "resolve", "absolute"}
# Names that hold paths: printing them prints this machine's file names.
PATH_NAME = re.compile(r"(?:^|_)(?:path|paths|dir|folder|file|filename|bbl)$", re.IGNORECASE)


def _code(cell_source: str) -> str:
    """The cell as Python, as IPython runs it (magics and shell lines become calls)."""
    from IPython.core.inputtransformer2 import TransformerManager

    return TransformerManager().transform_cell(cell_source)


def _called_name(node: ast.AST) -> str:
    if isinstance(node, ast.Call):
        func = node.func
        return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
    return ""


def _prints_a_path(call: ast.Call) -> bool:
    """print(...) of a path-valued name or call, also as a field of an f-string (``path``,
    ``out_dir.resolve()``; not ``path.duration``)."""
    values = []
    for arg in call.args:
        if isinstance(arg, ast.JoinedStr):
            values += [v.value for v in arg.values if isinstance(v, ast.FormattedValue)]
        else:
            values.append(arg)
    for value in values:
        if isinstance(value, ast.Name) and PATH_NAME.search(value.id):
            return True
        if isinstance(value, ast.Attribute) and PATH_NAME.search(value.attr):
            return True
        if _called_name(value) in PATH_RETURNING:
            return True
    return False


def static_leftovers(nb) -> list[str]:
    """What a notebook's code would print about the build, one line per finding."""
    found = []
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        where = f"cell {index + 1}"
        code = _code(cell.source)
        tree = ast.parse(code)
        for node in ast.walk(tree):
            name = _called_name(node)
            if isinstance(node, ast.Attribute) and node.attr in {"perf_counter", "monotonic",
                                                                  "process_time"}:
                found.append(f"{where}: wall-clock timing (time.{node.attr})")
            elif (isinstance(node, ast.Attribute) and node.attr == "time"
                  and getattr(node.value, "id", "") == "time"):
                found.append(f"{where}: wall-clock timing (time.time)")
            elif isinstance(node, ast.keyword) and node.arg == "progress" and not (
                    isinstance(node.value, ast.Constant) and node.value.value is False):
                found.append(f"{where}: progress={ast.unparse(node.value)} (a progress bar)")
            elif isinstance(node, ast.Call) and name == "print" and _prints_a_path(node):
                found.append(f"{where}: prints a path ({ast.unparse(node)[:80]})")
            elif name in {"tqdm", "trange"}:
                found.append(f"{where}: a tqdm progress bar")
        last = tree.body[-1] if tree.body else None
        if (isinstance(last, ast.Expr) and _called_name(last.value) in PATH_RETURNING
                and not code.rstrip().endswith(";")):
            found.append(f"{where}: ends on {ast.unparse(last.value)[:60]}, which displays "
                         "the path it returns (end the line with ';')")
    return found


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_notebook_code_prints_nothing_about_the_build(path):
    found = static_leftovers(nbformat.read(path, as_version=4))
    assert not found, f"{path.name}: " + "; ".join(found)


# --- the static check itself ------------------------------------------------------------------


def _notebook(*sources, outputs=None):
    nb = nbformat.v4.new_notebook()
    for i, src in enumerate(sources):
        cell = nbformat.v4.new_code_cell(src)
        if outputs and i in outputs:
            cell.outputs = outputs[i]
        nb.cells.append(cell)
    return nb


@pytest.mark.parametrize("source, needle", [
    ("import time\nt0 = time.perf_counter()", "time.perf_counter"),
    ("import time\nt0 = time.time()", "time.time"),
    ("run(n, progress=True)", "progress=True"),
    ("run(n, progress=show)", "progress=show"),
    ("from tqdm import tqdm\nfor i in tqdm(range(3)): pass", "tqdm"),
    ("print(fig_path)", "prints a path"),
    ("print(f'saved {out_dir}')", "prints a path"),
    ("print(plotting.save(fig, 'x'))", "prints a path"),
    ("plotting.save(fig, 'fig-1')", "ends on plotting.save"),
    ("%matplotlib inline\nPath('x').resolve()", "ends on"),
])
def test_static_check_finds(source, needle):
    found = static_leftovers(_notebook("x = 1", source))
    assert len(found) == 1 and needle in found[0] and found[0].startswith("cell 2")


@pytest.mark.parametrize("source", [
    "plotting.save(fig, 'fig-1');",
    "plotting.save(fig, 'fig-1')\nplt.show()",
    "run(n, progress=False)",
    "print(f'T = {p.T} s')",
    "t = np.arange(0, 10, p.T)\nprint(t.max())",
    "path = campaign.path\nprint(f'{path.duration:.0f} s')",
])
def test_static_check_passes(source):
    assert static_leftovers(_notebook(source)) == []


# --- build_leftovers on executed outputs -------------------------------------------------------


def _stream(text, name="stdout"):
    return nbformat.v4.new_output("stream", name=name, text=text)


def _result(text):
    return nbformat.v4.new_output("execute_result", data={"text/plain": text},
                                  execution_count=1)


@pytest.mark.parametrize("output, kind", [
    (_result("PosixPath('/tmp/quadmodel-x/figures/fig-8-4.png')"), "path"),
    (_stream("saved /home/user/quadmodel/figures/a.png\n"), "path"),
    (_stream(f"wrote {report_execution._REPO}/figures/a.png\n"), "path"),
    (_stream("notebook computations: 6.1 s\n"), "timing"),
    (_stream("36 runs of 60 s in 3.2 s\n"), "timing"),
    (_stream("section 16.2 ran in 41.0 s\n"), "timing"),
    (_stream("notebook body: 80.4 s\n"), "timing"),
    (_stream("tracking: 100%|##########| 12/12 [00:03<00:00,  3.41it/s]\n", "stderr"),
     "progress bar"),
    (_stream("\rtracking [#########.....................] 4/12 3 s", "stderr"),
     "progress bar"),
    (_stream("No blackbox log at ../../shared/data/betaflight/x.bbl; skipping\n"),
     "missing file"),
    (nbformat.v4.new_output("error", ename="ValueError", evalue="bad", traceback=[]),
     "traceback"),
    (_stream("findfont: Font family ['STIXGeneral'] not found. Falling back to DejaVu Sans.\n",
             "stderr"), "font warning"),
])
def test_build_leftovers_finds(output, kind):
    nb = _notebook("x = 1", "y = 2", outputs={1: [_stream("T = 0.01 s\n"), output]})
    found = build_leftovers(nb)
    assert len(found) == 1, found
    assert found[0].startswith(f"cell 2, ") and f", {kind}: " in found[0]


def test_build_leftovers_passes_what_a_report_prints():
    """Physical times, units with slashes and tables are results, not leftovers."""
    nb = _notebook("x", outputs={0: [
        _stream("T = 0.01 s, m = 0.98 kg, I_f = -0.3559 N s/m\n"),
        _stream("rise time 0.9 s, settling in 6.4 s\n"),
        _stream("36 runs of 60 s: mean distance 0.08 m\n"),
        _stream("median velocity frequency 0.785 rad/s; lead LQ 0.210 s, PID 0.180 s\n"),
        _result("   mean_abs_x  max_abs_x\nLQ  0.001  0.002"),
        nbformat.v4.new_output("display_data", data={"image/png": "iVBORw0KGgo=",
                                                     "text/plain": "<Figure size 700x520>"}),
    ]})
    assert build_leftovers(nb) == []


def test_build_leftovers_reads_only():
    nb = _notebook("x", outputs={0: [_stream("No such file: a.bbl\n")]})
    before = nbformat.writes(nb)
    assert len(build_leftovers(nb)) == 1
    assert nbformat.writes(nb) == before


def test_leftovers_error_names_notebook_and_findings():
    exc = NotebookLeftoversError(Path("notebooks/99-x.ipynb"),
                                 [f"cell {i}, stdout, timing: 'in 1 s'" for i in range(7)])
    assert isinstance(exc, ReportError)
    msg = str(exc)
    assert "99-x.ipynb" in msg and "cell 0, stdout" in msg and "and 2 more" in msg
    assert "progress=False" in msg


def test_execute_notebooks_refuses_bad_jobs():
    for jobs in (0, -1, 1.5, True):
        with pytest.raises(ReportError, match="jobs"):
            report_execution.execute_notebooks([], jobs=jobs)


def test_execute_notebooks_keeps_order_starts_longest_first(monkeypatch, tmp_path):
    started = []

    def fake(path, timeout=600, *, refuse_leftovers=False):
        assert refuse_leftovers  # the build refuses leftovers by default
        started.append(path.name)
        return nbformat.v4.new_notebook(metadata={"name": path.name})

    monkeypatch.setattr(report_execution, "execute_notebook", fake)
    paths = [tmp_path / n for n in ("03-a.ipynb", "10-b.ipynb", "16-c.ipynb", "A-d.ipynb")]
    out = report_execution.execute_notebooks(
        paths, jobs=1, expected_seconds={"16-c.ipynb": 100.0, "A-d.ipynb": 50.0})
    assert [nb.metadata["name"] for nb, _ in out] == [p.name for p in paths]
    assert all(seconds >= 0 for _, seconds in out)
    assert started == ["16-c.ipynb", "A-d.ipynb", "03-a.ipynb", "10-b.ipynb"]


@pytest.mark.slow
def test_execute_notebooks_raises_first_failure_in_order(tmp_path):
    # real kernels in the worker processes of a parallel build (a monkeypatched
    # execute_notebook would not reach them); the errors come back pickled
    paths = [tmp_path / n for n in ("03-a.ipynb", "10-b.ipynb", "16-c.ipynb")]
    for path, source in zip(paths, ["print(1)", "import os\nprint(os.getcwd())",
                                    "import os\nprint(os.getcwd())"]):
        nbformat.write(_notebook(source), path)
    with pytest.raises(NotebookLeftoversError, match=r"10-b\.ipynb.*also failed: 16-c\.ipynb"):
        report_execution.execute_notebooks(paths, jobs=2)


@pytest.mark.slow
def test_execute_notebooks_runs_kernels_side_by_side_and_refuses_leftovers(tmp_path):
    """Two real kernels at once: outputs come back in the given order, and a notebook that
    prints its folder is refused by name, also when another notebook is clean."""
    clean, dirty = tmp_path / "03-clean.ipynb", tmp_path / "05-dirty.ipynb"
    nbformat.write(_notebook("print(sum(range(10)))"), clean)
    nbformat.write(_notebook("import os\nprint(os.getcwd())"), dirty)
    out = report_execution.execute_notebooks([clean, clean], jobs=2)
    assert [nb.cells[0].outputs[0].text for nb, _ in out] == ["45\n", "45\n"]
    with pytest.raises(NotebookLeftoversError, match=r"05-dirty\.ipynb.*cell 1, stdout, path"):
        report_execution.execute_notebooks([clean, dirty], jobs=2)
    kept = report_execution.execute_notebooks([dirty], refuse_leftovers=False)
    assert kept[0][0].cells[0].outputs[0].text.strip() == str(tmp_path)


@pytest.mark.slow
def test_execute_notebook_gives_one_stream_per_cell_whatever_the_load(tmp_path):
    """A flush between prints splits stdout in two outputs; the build merges them, so the
    executed notebook does not depend on when the kernel flushed."""
    path = tmp_path / "03-split.ipynb"
    nbformat.write(_notebook("import time\nprint('a', flush=True)\ntime.sleep(0.5)\nprint('b')"),
                   path)
    outputs = report_execution.execute_notebook(path).cells[0].outputs
    assert [(o.output_type, o.name, o.text) for o in outputs] == [("stream", "stdout", "a\nb\n")]


def test_report_kernels_keep_matplotlib_settings_in_this_environment(tmp_path):
    # a font cache shared with another (deleted) environment names missing font files and
    # prints findfont warnings into the report: the kernels use their own
    import json
    import sys

    name = report_execution._write_kernelspec(tmp_path)
    env = json.loads((tmp_path / name / "kernel.json").read_text())["env"]
    assert Path(env["MPLCONFIGDIR"]).is_relative_to(sys.prefix)
    assert list(Path(env["MPLCONFIGDIR"]).glob("fontlist-*.json"))  # built before any kernel
