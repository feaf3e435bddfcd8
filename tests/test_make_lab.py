"""`make lab` and its parts: --allow-root survives LAB_ARGS, the notebooks name the kernel that
`make kernel` registers, and `make nbstripout`'s git filter stages notebooks without outputs
(so a notebook JupyterLab autosaved with outputs still commits clean); `make help` names the
report's --with-code."""

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
VENV = Path(sys.executable).parent.parent  # the venv running the tests (make's VENV)
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def make(*args, cwd=ROOT):
    out = subprocess.run(["make", "--no-print-directory", *args], cwd=cwd,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def git(*args, cwd):
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@example.org",
                           *args], cwd=cwd, capture_output=True, text=True, check=True).stdout


def test_lab_keeps_allow_root_when_lab_args_are_given():
    lines = make("-n", "lab", "LAB_ARGS=--no-browser --port 8889").splitlines()
    lab = [line for line in lines if "jupyter lab" in line]
    assert len(lab) == 1
    words = shlex.split(lab[0])
    assert words[-3:] == ["--no-browser", "--port", "8889"]
    # JupyterLab exits at once as root without it (containers, CI machines)
    assert ("--allow-root" in words) == (os.geteuid() == 0)


def test_notebooks_name_the_kernel_make_kernel_registers():
    installs = [shlex.split(line) for line in make("-n", "kernel").splitlines()
                if "ipykernel install" in line]
    # --sys-prefix: the venv's JupyterLab; --user: a system Jupyter and VS Code
    assert sorted(w for words in installs for w in words if w in ("--user", "--sys-prefix")) \
        == ["--sys-prefix", "--user"]
    specs = set()
    for words in installs:
        specs.add((words[words.index("--name") + 1], words[words.index("--display-name") + 1]))
        env = [tuple(words[i + 1:i + 3]) for i, w in enumerate(words) if w == "--env"]
        assert ("OPENBLAS_NUM_THREADS", "1") in env and ("OMP_NUM_THREADS", "1") in env
    assert specs == {("quadmodel", "Python (quadmodel)")}
    wrong = {}
    for path in NOTEBOOKS:
        spec = nbformat.read(path, as_version=4).metadata.get("kernelspec", {})
        if (spec.get("name"), spec.get("display_name"), spec.get("language")) != \
                ("quadmodel", "Python (quadmodel)", "python"):
            wrong[path.name] = spec
    assert not wrong, f"kernelspec is not the project's kernel: {wrong}"


def test_help_names_the_report_flag_that_prints_the_code():
    assert "REPORT_ARGS=--with-code" in make("help")
    cli = subprocess.run([sys.executable, "-m", "quadmodel", "report", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert "--with-code" in cli.stdout


@pytest.fixture(scope="module")
def clone_with_filter(tmp_path_factory):
    """A git repository with the project's Makefile and .gitattributes in which `make
    nbstripout` has run (against the test's venv, which is not reinstalled: -o)."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    repo = tmp_path_factory.mktemp("labclone")
    for name in ("Makefile", ".gitattributes", "pyproject.toml"):
        shutil.copy2(ROOT / name, repo / name)
    git("init", "-q", cwd=repo)
    out = make("-s", f"VENV={VENV}", "-o", f"{VENV}/.stamp", "nbstripout", cwd=repo)
    assert "strips notebook outputs" in out
    return repo


def notebook_with_outputs() -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("print('hello')", id="cell-a")
    cell.execution_count = 3
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="OUTPUT-TEXT\n")]
    nb.cells = [nbformat.v4.new_markdown_cell("# t", id="cell-m"), cell]
    nb.metadata["kernelspec"] = {"display_name": "Python (quadmodel)", "language": "python",
                                 "name": "quadmodel"}
    # what a running kernel writes (JupyterLab saves it): the version differs by machine
    nb.metadata["language_info"] = {
        "codemirror_mode": {"name": "ipython", "version": 3}, "file_extension": ".py",
        "mimetype": "text/x-python", "name": "python", "nbconvert_exporter": "python",
        "pygments_lexer": "ipython3", "version": "3.11.7"}
    return nb


@pytest.mark.slow
def test_a_notebook_saved_with_outputs_is_staged_without_them(clone_with_filter):
    repo = clone_with_filter
    (repo / "notebooks").mkdir()
    path = repo / "notebooks" / "x.ipynb"
    nbformat.write(notebook_with_outputs(), path)
    saved = path.read_text()
    git("add", "notebooks/x.ipynb", cwd=repo)
    staged = nbformat.reads(git("show", ":notebooks/x.ipynb", cwd=repo), as_version=4)
    code = staged.cells[1]
    assert code.outputs == [] and code.execution_count is None
    assert code.source == "print('hello')" and code.id == "cell-a"  # ids kept
    assert staged.metadata.kernelspec.name == "quadmodel"
    assert staged.metadata.language_info == {"name": "python"}
    assert "OUTPUT-TEXT" not in git("diff", "--cached", cwd=repo)
    assert path.read_text() == saved  # the work tree keeps its outputs
    # committed, then autosaved with other outputs: no diff, and nothing to commit once
    # staged (git status may list the file until then: its size differs from the index's)
    git("commit", "-q", "-m", "x", cwd=repo)
    path.write_text(saved.replace("OUTPUT-TEXT", "OTHER-OUTPUT"))
    assert git("diff", "--", "notebooks", cwd=repo) == ""
    git("add", "notebooks/x.ipynb", cwd=repo)
    assert git("status", "--porcelain", "--", "notebooks", cwd=repo) == ""


@pytest.mark.slow
def test_the_filter_leaves_the_committed_notebooks_as_they_are(clone_with_filter, tmp_path):
    """Staging an unchanged notebook changes nothing (cell ids and formatting are kept)."""
    clean = git("config", "--get", "filter.nbstripout.clean", cwd=clone_with_filter).strip()
    committed = {}
    for path in NOTEBOOKS:
        rel = path.relative_to(ROOT).as_posix()
        shown = subprocess.run(["git", "show", f"HEAD:{rel}"], cwd=ROOT, capture_output=True,
                               text=True)
        if shown.returncode == 0:  # else a notebook not committed yet
            committed[path.name] = shown.stdout
            (tmp_path / path.name).write_text(shown.stdout)
    assert committed
    # the same command with file names strips them in place: one process for all
    subprocess.run(f"{clean} {' '.join(shlex.quote(n) for n in committed)}", shell=True,
                   cwd=tmp_path, check=True, capture_output=True, timeout=300)
    changed = [n for n, text in committed.items() if (tmp_path / n).read_text() != text]
    assert not changed, f"nbstripout would rewrite {changed}"


def test_kernelspec_written_by_ipykernel_runs_the_venv(tmp_path):
    """What `make kernel` writes (here under a temporary prefix): the venv's interpreter and
    one BLAS thread, under the notebooks' kernel name."""
    line = next(line for line in make("-n", "kernel").splitlines() if "--user" in line)
    words = shlex.split(line)
    words[words.index("--user")] = f"--prefix={tmp_path}"
    subprocess.run([sys.executable, *words[1:]], check=True, capture_output=True, timeout=120)
    spec = json.loads((tmp_path / "share/jupyter/kernels/quadmodel/kernel.json").read_text())
    assert spec["argv"][0] == sys.executable
    assert spec["display_name"] == "Python (quadmodel)"
    assert spec["env"] == {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    assert re.search(r"ipykernel", " ".join(spec["argv"]))
