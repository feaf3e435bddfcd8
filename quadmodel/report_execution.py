"""Execute chapter notebooks from clean kernels of this interpreter, deterministically, and
refuse build leftovers in their outputs.

Execution trap: with ``MPLBACKEND=Agg`` in its environment ipykernel does not select the inline
backend, so figures would silently be missing from the outputs; the kernel start-up file
(``templates/kernel_startup.py``) switches pyplot to inline. The same file gives DataFrames
a LaTeX repr with escaped underscores, for the PDF (unscaled longtables of at least 8 pt).

A report prints what the notebooks compute, never how the build went: `build_leftovers` finds
paths of this machine, wall-clock timings, progress bars, missing-file notices and tracebacks
in an executed notebook's outputs, and the report build (`execute_notebooks`) refuses a
notebook that has any (:class:`NotebookLeftoversError`). stderr is checked too, because nbclient records stderr
streams as outputs like stdout, and nbconvert prints both.

`execute_notebooks` runs several notebooks at once (each in its own kernel process, so a
thread per notebook only waits on its kernel), the longest first; outputs do not depend on
the order or the concurrency, since every notebook seeds its own randomness.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable, Sequence

import nbformat

from quadmodel.memo import memo
from quadmodel.report_chapters import TEMPLATES, ReportError

__all__ = ["KERNEL_STARTUP", "MPL_CONFIG", "LEFTOVER_PATTERNS", "EXPECTED_SECONDS",
           "NotebookExecutionError", "NotebookLeftoversError", "build_leftovers",
           "execute_notebook", "execute_notebooks"]

KERNEL_STARTUP = TEMPLATES / "kernel_startup.py"

_REPO = str(Path(__file__).resolve().parent.parent)

#: What a report must not print, by kind: each is searched line by line in every text output.
#: The timing pattern wants a word about running next to a duration, so that physical times
#: ("rise time 0.9 s", "T = 0.01 s") pass.
LEFTOVER_PATTERNS: dict[str, re.Pattern] = {
    "path": re.compile(r"PosixPath\(|WindowsPath\(|(?<![\w.~])/(?:tmp|home|root|work|usr|var)/"
                       + "|" + re.escape(_REPO)),
    "timing": re.compile(
        r"(?:\b(?:ran|run|runs|computed|computations|elapsed|took|finished|done|body|wall)\b"
        r"[^\n]*?\bin \d+(?:\.\d+)?\s*(?:s|ms|sec|seconds|min)\b\.?\s*$)"
        r"|(?:\b(?:computations|elapsed|wall[- ]clock|body|took)\b\s*[:=]?\s*\d+(?:\.\d+)?"
        r"\s*(?:s|ms|sec|seconds|min)\b)", re.IGNORECASE),
    "progress bar": re.compile(r"it/s\]|s/it\]|\d+%\|[^|\n]*\||\|[#\u2588\u2589\u258a\u258b"
                               r"\u258c\u258d\u258e\u258f]{3,}|\[[#]{2,}[.#]*\]|\r"),
    "missing file": re.compile(r"No blackbox log|No such file|FileNotFoundError|not found at\b",
                               re.IGNORECASE),
    "traceback": re.compile(r"Traceback \(most recent call last\)"),
    # matplotlib's font notices: a font the build cannot find shows up as a warning on the page
    "font warning": re.compile(r"findfont: Font family|Glyph \d+ .* missing from font"
                               r"|building the font cache", re.IGNORECASE),
}

_TEXT_MIMES = ("text/plain", "text/html", "text/markdown", "text/latex")
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _output_texts(output) -> list[tuple[str, str]]:
    """(where, text) of one output: its stream, text representations, or error."""
    kind = output.get("output_type")
    if kind == "stream":
        text = output.get("text", "")
        return [(output.get("name", "stream"), "".join(text) if isinstance(text, list) else text)]
    if kind == "error":
        return [("error", f"{output.get('ename', '')}: {output.get('evalue', '')}\n"
                          "Traceback (most recent call last)")]
    data = output.get("data", {})
    texts = []
    for mime in _TEXT_MIMES:
        if mime in data:
            text = data[mime]
            texts.append((mime, "".join(text) if isinstance(text, list) else text))
    return texts


def build_leftovers(nb) -> list[str]:
    """What an executed notebook prints about its build, one line per finding.

    Searches every code cell's outputs (stdout and stderr streams, text/plain, HTML, Markdown
    and LaTeX representations, errors) line by line for `LEFTOVER_PATTERNS`; a finding reads
    ``"cell 5, stdout, timing: 'runs of 60 s in 3.2 s'"`` (cells counted from 1, as Jupyter
    shows them). Outputs of cells tagged to hide their output are searched too: the
    executed notebook is part of the build. The notebook is only read.
    """
    found = []
    for index, cell in enumerate(nb.get("cells", [])):
        if cell.get("cell_type") != "code":
            continue
        for output in cell.get("outputs", []):
            for where, text in _output_texts(output):
                text = _ANSI.sub("", text)
                # a carriage return is a progress bar redrawing itself: search it whole
                lines = text.split("\n") if "\r" not in text else [text]
                for line in lines:
                    for kind, pattern in LEFTOVER_PATTERNS.items():
                        if pattern.search(line):
                            shown = " ".join(line.replace("\r", " ").split())
                            found.append(f"cell {index + 1}, {where}, {kind}: {shown[:120]!r}")
                            break
    return found


def _rebuild_error(cls, args, state):
    """An error of this module as it was pickled (`execute_notebooks`' worker processes)."""
    error = cls.__new__(cls)
    error.args = args
    error.__dict__.update(state)
    return error


def _reduce_error(self):
    # The constructors take the pieces of the message, not the message: rebuild the
    # instance from its state instead of calling __init__ with ``args``.
    return (_rebuild_error, (type(self), self.args, self.__dict__))


class NotebookExecutionError(ReportError):
    """A cell of a notebook failed (raised, timed out, or the kernel died).

    The message is one line: the notebook's path, the cell (number and first line), the
    last line of the error and the fix; ``details`` keeps the whole traceback."""

    def __init__(self, notebook: Path, cell_index: int | None, n_cells: int, cell_source: str,
                 reason: str):
        self.notebook = Path(notebook)
        self.cell_index = cell_index
        self.details = reason.rstrip()
        where = "kernel start-up" if cell_index is None else f"cell {cell_index + 1} of {n_cells}"
        first_line = cell_source.strip().splitlines()[0] if cell_source.strip() else ""
        msg = f"{self.notebook}: {where} failed"
        if first_line:
            msg += f" (starts with: {first_line[:80]!r})"
        lines = [ln.strip() for ln in self.details.splitlines() if ln.strip()]
        msg += f": {lines[-1][:300] if lines else 'no error message'}; "
        msg += ("raise --timeout or make the cell faster" if "timed out" in self.details
                else "run the notebook in Jupyter to see the traceback and fix that cell")
        super().__init__(msg)

    __reduce__ = _reduce_error


class NotebookLeftoversError(ReportError):
    """An executed notebook prints something about the build (`build_leftovers`)."""

    def __init__(self, notebook: Path, leftovers: Sequence[str]):
        self.notebook = Path(notebook)
        self.leftovers = list(leftovers)
        shown = "; ".join(self.leftovers[:5])
        more = f"; and {len(self.leftovers) - 5} more" if len(self.leftovers) > 5 else ""
        super().__init__(
            f"{self.notebook}: prints build leftovers (paths, timings, progress bars, missing-file "
            f"notices or tracebacks): {shown}{more}; remove those prints (end a cell whose last "
            "line returns a path with ';', pass progress=False, drop wall-clock timings)")

    __reduce__ = _reduce_error


#: matplotlib's settings and font list for the report's kernels, inside this environment.
MPL_CONFIG = Path(sys.prefix) / "share" / "quadmodel" / "matplotlib"


@memo(None)
def _font_list() -> None:
    """Build matplotlib's font list in `MPL_CONFIG` before any kernel starts, so that no
    notebook prints "Matplotlib is building the font cache" on a fresh environment."""
    subprocess.run([sys.executable, "-c", "import matplotlib.font_manager"], check=False,
                   env={**os.environ, "MPLCONFIGDIR": str(MPL_CONFIG)}, capture_output=True)


def _write_kernelspec(folder: Path) -> str:
    """A throw-away kernelspec running *this* interpreter (the venv), with the report settings."""
    from ipykernel.kernelspec import get_kernel_dict

    _font_list()
    spec = get_kernel_dict(extra_arguments=[
        "--HistoryManager.enabled=False",  # no ~/.ipython history database writes
        f"--IPKernelApp.exec_files={KERNEL_STARTUP}",
    ])
    spec["display_name"] = "Python (quadmodel report build)"
    spec["env"] = {
        "MPLBACKEND": "Agg",
        # matplotlib's font list of this environment, not the user's shared cache: a cache
        # written by another (since deleted) environment names font files that are gone,
        # and every first plot with maths then prints "findfont: ... not found"
        "MPLCONFIGDIR": str(MPL_CONFIG),
        "PYDEVD_DISABLE_FILE_VALIDATION": "1",  # silences the debugger's frozen-modules note
    }
    name = "quadmodel-report"
    (folder / name).mkdir(parents=True, exist_ok=True)
    (folder / name / "kernel.json").write_text(json.dumps(spec, indent=1), encoding="utf-8")
    return name


def execute_notebook(path: str | os.PathLike, timeout: int = 600, *,
                     refuse_leftovers: bool = False) -> nbformat.NotebookNode:
    """Execute a notebook from a clean kernel and return the executed copy.

    The kernel runs the current interpreter (so the venv's packages), starts in the notebook's
    folder, has ``MPLBACKEND=Agg`` in its environment (figures are still captured inline) and
    every cell gets at most ``timeout`` seconds.  Cell timings are not recorded, so executing
    twice gives identical outputs for deterministic code.  The file at ``path`` is only read.
    Raises :class:`NotebookExecutionError` naming the notebook and the failing cell, and
    with ``refuse_leftovers`` :class:`NotebookLeftoversError` when the outputs print anything
    about the build (`build_leftovers`; the report build refuses those, `execute_notebooks`).
    """
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    path = Path(path).resolve()
    try:
        nb = nbformat.read(path, as_version=4)
    except OSError:
        raise
    except Exception as exc:  # nbformat: NotJSONError, validation or version errors
        raise ReportError(f"{path}: not a readable notebook ({type(exc).__name__}: "
                          f"{' '.join(str(exc).split())[:200]}); restore it (git checkout) or "
                          "repair it in Jupyter") from exc
    current: dict[str, int | None] = {"index": None}

    def on_cell_start(cell, cell_index):  # noqa: ARG001 - hook signature
        current["index"] = cell_index

    with tempfile.TemporaryDirectory(prefix="quadmodel-kernel-") as tmp:
        kernel_name = _write_kernelspec(Path(tmp))
        km_kwargs = {"kernel_name": kernel_name,
                     "kernel_spec_manager": KernelSpecManager(kernel_dirs=[tmp])}
        if "transport_encryption" in AsyncKernelManager.class_trait_names():
            km_kwargs["transport_encryption"] = "auto"  # CurveZMQ when the kernel supports it
        km = AsyncKernelManager(**km_kwargs)
        client = NotebookClient(
            nb,
            km=km,
            kernel_name=kernel_name,
            timeout=timeout,
            startup_timeout=120,
            record_timing=False,
            allow_errors=False,
            resources={"metadata": {"path": str(path.parent)}},
            on_cell_start=on_cell_start,
        )
        try:
            # cleanup_kc: shut the kernel down afterwards although we made the kernel manager
            client.execute(cleanup_kc=True)
        except (CellExecutionError, CellTimeoutError, DeadKernelError, TimeoutError,
                RuntimeError) as exc:
            index = current["index"]
            source = nb.cells[index].source if index is not None else ""
            if index is not None and isinstance(exc, (CellTimeoutError, TimeoutError)):
                reason = f"timed out (limit {timeout} s per cell, --timeout): {exc}"
            elif isinstance(exc, DeadKernelError):
                reason = f"the kernel died: {exc}"
            else:
                reason = str(exc)
            reason = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", reason)  # traceback colours
            raise NotebookExecutionError(path, index, len(nb.cells), source, reason) from exc
    # Deterministic metadata: the kernelspec of the source notebook stays as the author set it.
    # How the kernel chunks a cell's stdout depends on the machine's load: one stream each.
    from nbconvert.preprocessors import CoalesceStreamsPreprocessor

    nb, _ = CoalesceStreamsPreprocessor().preprocess(nb, {})
    if refuse_leftovers:
        leftovers = build_leftovers(nb)
        if leftovers:
            raise NotebookLeftoversError(path, leftovers)
    return nb


#: Seconds each notebook takes alone on a fresh clone (2 shared cores, build of Dec 2026): only
#: the order in which `execute_notebooks` starts them (longest first); never a result, never
#: asserted, and a stale entry costs wall time only. A notebook not listed counts as 30 s.
#: 11 is the first to ask for the scorecard: it computes it (about 25 s of its 37) into the disk
#: cache (`quadmodel.scorecard.cached_scorecard`) and 04, 08, 15 and B, which start later, read
#: it. Keep 11 among the first two: a notebook that asks while 11 is still computing computes
#: it a second time (same rows, written atomically, but 25 s of a core lost).
EXPECTED_SECONDS = {
    "11-lq.ipynb": 37.0, "16-future-work.ipynb": 29.0, "14-flight-tests.ipynb": 27.0,
    "04-system-identification.ipynb": 11.0, "13-closed-loop.ipynb": 9.0, "10-pid.ipynb": 7.0,
    "12-moving-platform.ipynb": 6.0, "06-linearisation.ipynb": 6.0,
    "08-model-verification.ipynb": 5.0, "03-first-principles.ipynb": 5.0,
    "05-nonlinearities.ipynb": 4.5, "15-conclusions.ipynb": 3.0, "A-appendix.ipynb": 3.0,
    "07-state-space.ipynb": 3.0, "B-scorecard.ipynb": 2.5,
}
_UNKNOWN_SECONDS = 30.0


def _execute_timed(path: Path, timeout: int, refuse_leftovers: bool):
    """(executed notebook or the `ReportError` it raised, wall seconds): one job of
    `execute_notebooks`, in a worker process or in this one."""
    t0 = time.perf_counter()
    try:
        nb = execute_notebook(path, timeout=timeout, refuse_leftovers=refuse_leftovers)
    except ReportError as exc:
        return exc, time.perf_counter() - t0
    return nb, time.perf_counter() - t0


def execute_notebooks(paths: Sequence[str | os.PathLike], timeout: int = 600, *, jobs: int = 2,
                      expected_seconds: dict[str, float] | None = None,
                      on_done: Callable[[Path, float], None] | None = None,
                      refuse_leftovers: bool = True,
                      ) -> list[tuple[nbformat.NotebookNode, float]]:
    """Execute notebooks ``jobs`` at a time (`execute_notebook` each) and return
    ``(executed notebook, seconds)`` in the order of ``paths``.

    With ``jobs`` > 1 each notebook is executed in a worker process of its own (spawned):
    two notebook clients in one process, each in a thread with its own event loop, now and
    then lost a kernel message and waited out a ten-minute timeout (notebook 11, whose widgets
    talk to the client). Notebooks start longest first by ``expected_seconds`` (default
    `EXPECTED_SECONDS`, by file name), so that the longest does not start last and leave the
    other worker idle; the order and ``jobs`` change only the wall time, never the outputs.
    ``seconds`` is the wall time of each notebook (with others running alongside).
    ``on_done(path, seconds)`` is called as each finishes. A notebook whose outputs print anything about the
    build is refused (`build_leftovers`; ``refuse_leftovers=False`` keeps it). When a
    notebook fails, the others still run to the end, and the error of the first failing
    notebook in ``paths`` order is raised (`NotebookExecutionError` or
    `NotebookLeftoversError`), its message ending with the names of any others that failed.
    """
    paths = [Path(p) for p in paths]
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ReportError(f"jobs {jobs!r}: must be a whole number >= 1 (notebooks executed at "
                          "once; 2 on a two-core machine)")
    expected = EXPECTED_SECONDS if expected_seconds is None else expected_seconds
    order = sorted(range(len(paths)),
                   key=lambda i: (-expected.get(paths[i].name, _UNKNOWN_SECONDS), i))

    results: list = [None] * len(paths)

    def done(i, result):
        results[i] = result
        if on_done is not None and not isinstance(result[0], ReportError):
            on_done(paths[i], result[1])

    if jobs == 1 or len(paths) <= 1:
        for i in order:
            done(i, _execute_timed(paths[i], timeout, refuse_leftovers))
    else:
        context = multiprocessing.get_context("spawn")  # no fork of a process with threads
        with ProcessPoolExecutor(max_workers=min(jobs, len(paths)), mp_context=context) as pool:
            futures = {pool.submit(_execute_timed, paths[i], timeout, refuse_leftovers): i
                       for i in order}
            for future in as_completed(futures):
                done(futures[future], future.result())
    failed = [(p, r) for p, (r, _) in zip(paths, results) if isinstance(r, ReportError)]
    if failed:
        first = failed[0][1]
        if len(failed) > 1:
            first.args = (f"{first.args[0]} (also failed: "
                          f"{', '.join(p.name for p, _ in failed[1:])})",)
        raise first
    return results
