"""The command line's boundary and the safety of the user's files: every refusal is one line
``error: <input>: <what is wrong>; <fix>`` with exit 2, output is written whole or not at all,
a build deletes only what it wrote, JSON is strict, and no input file is changed.

Real files in tmp_path; commands run in-process through `quadmodel.__main__.main` except where
the operating system has to be in the loop (pipes, file-size limits, ``/dev/full`` as stdout).
"""

from __future__ import annotations

import builtins
import errno
import gzip
import hashlib
import io
import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from quadmodel import files, report, scorecard
from quadmodel.__main__ import main
from quadmodel.errors import QuadmodelError
from quadmodel.report_html import MATHJAX_SUBSET

REPO = Path(__file__).resolve().parent.parent
PRECISE = REPO / "data" / "synthetic" / "identification_flight_precise.csv.gz"
BBL = REPO / "data" / "betaflight" / "example_smooth_tune.BBL"
PUBLISHED = REPO / "data" / "published.toml"
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def run(capsys, *argv):
    """(exit code, stdout, stderr) of ``python -m quadmodel *argv``, in-process."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_refusal(code, err, *names, fix=True):
    """Exit 2 and exactly one line ``error: ...`` naming every one of `names`, no traceback;
    `fix`: with a fix after ``;``."""
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert ";" in lines[0] or not fix, f"no fix after the problem: {err}"
    for name in names:
        assert str(name) in lines[0], (name, err)
    return lines[0]


def strict_json(text: str):
    def no_constant(name):
        raise AssertionError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=no_constant)


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """30 s (60-90 s, roll excited) of the precise synthetic flight as .csv and .csv.gz, and
    a copy of the real BBL."""
    folder = tmp_path_factory.mktemp("logs")
    with gzip.open(PRECISE, "rt") as fh:
        lines = fh.readlines()
    text = lines[0] + "".join(lines[6001:9002])
    csv = folder / "flight.csv"
    csv.write_text(text)
    gz = folder / "flight.csv.gz"
    gz.write_bytes(gzip.compress(text.encode(), mtime=0))
    bbl = folder / "flight.BBL"
    shutil.copyfile(BBL, bbl)
    return {"csv": csv, "gz": gz, "bbl": bbl}


@pytest.fixture()
def fake_mathjax(tmp_path, monkeypatch):
    root = tmp_path / "mathjax-src"
    for rel in MATHJAX_SUBSET:
        target = root / rel if rel.endswith(".js") else root / rel / "placeholder.js"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text("/* fake */\n")
    monkeypatch.setenv("QUADMODEL_MATHJAX_DIR", str(root))
    return root


def notebook(path: Path, *sources: str) -> Path:
    import nbformat
    from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

    nb = new_notebook()
    nb.cells = [new_markdown_cell("# Tiny")] + [new_code_cell(s) for s in sources]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    nbformat.write(nb, path)
    return path


# ------------------------------------------------------------------------ data loss


def test_report_refuses_a_latex_folder_it_did_not_write(tmp_path, capsys, monkeypatch):
    out = tmp_path / "build"
    (out / "latex").mkdir(parents=True)
    mine = out / "latex" / "my.tex"
    mine.write_text("\\documentclass{article} my thesis\n")
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    notebook(nbs / "03-x.ipynb", "raise SystemExit('must not run')")
    monkeypatch.setattr(report, "check_pdf_tools", lambda: None)  # the refusal comes first
    code, _, err = run(capsys, "report", "--notebooks", nbs, "--out", out)
    line = assert_refusal(code, err, out / "latex", "--out")
    assert "did not write" in line
    assert mine.read_text() == "\\documentclass{article} my thesis\n"
    assert sorted(p.name for p in out.iterdir()) == ["latex"]  # nothing created, nothing run


@pytest.mark.parametrize("folder", ["html/mathjax", "html", "executed"])
def test_report_refuses_any_folder_it_did_not_write(tmp_path, capsys, fake_mathjax, folder):
    out = tmp_path / "build"
    (out / folder).mkdir(parents=True)
    (out / folder / "keep.js").write_text("user's file\n")
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    notebook(nbs / "03-x.ipynb", "raise SystemExit('must not run')")
    code, _, err = run(capsys, "report", "--no-pdf", "--notebooks", nbs, "--out", out)
    assert_refusal(code, err, out / folder.split("/")[0])  # the outermost one not owned
    assert (out / folder / "keep.js").read_text() == "user's file\n"
    assert not (out / "executed" / "03-x.ipynb").exists()


@pytest.mark.slow
def test_rebuild_deletes_only_what_the_build_wrote_and_inputs_stay(tmp_path, capsys,
                                                                   fake_mathjax):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    nb = notebook(nbs / "03-x.ipynb", "print('first build')")
    out = tmp_path / "build"
    code, _, err = run(capsys, "report", "--no-pdf", "--notebooks", nbs, "--out", out)
    assert code == 0, err
    for folder in ("executed", "html", "html/mathjax"):
        assert (out / folder / files.MANIFEST).is_file()
    manifest = strict_json((out / "html" / files.MANIFEST).read_text())
    assert {"03-x.html", "index.html"} <= set(manifest)
    users = [out / "html" / "notes.txt", out / "html" / "mathjax" / "extensions" / "mine.js",
             out / "executed" / "scratch.ipynb", out / "bench.log"]
    for f in users:
        f.write_text(f"user {f.name}\n")
    notebook(nbs / "03-x.ipynb", "print('second build')")
    notebook(nbs / "05-y.ipynb", "print('five')")
    before = {p: digest(p) for p in nbs.iterdir()}
    code, _, err = run(capsys, "report", "--no-pdf", "--notebooks", nbs, "--out", out)
    assert code == 0, err
    for f in users:
        assert f.read_text() == f"user {f.name}\n", f
    assert "second build" in (out / "executed" / "03-x.ipynb").read_text()
    assert (out / "html" / "05-y.html").is_file()
    assert {p: digest(p) for p in nbs.iterdir()} == before  # notebooks only read
    assert not list(out.rglob(".*.tmp*"))  # no temporary file left behind
    assert nb.exists()


def test_owned_folder_removes_only_listed_files_and_never_overwrites_unlisted(tmp_path):
    owned = files.OwnedFolder.claim(tmp_path / "out")
    files.write_text(owned.target("sub/a.txt"), "ours\n")
    (owned.root / "sub" / "user.txt").write_text("theirs\n")
    (owned.root / "b.txt").write_text("theirs too\n")
    with pytest.raises(files.OutputError, match="b.txt: exists and was not written"):
        owned.target("b.txt")
    again = files.OwnedFolder.claim(tmp_path / "out")
    assert again.files == {"sub/a.txt"}
    again.clear()
    assert not (owned.root / "sub" / "a.txt").exists()
    assert (owned.root / "sub" / "user.txt").read_text() == "theirs\n"
    assert (owned.root / "b.txt").read_text() == "theirs too\n"
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "x").write_text("x")
    with pytest.raises(files.OutputError, match="did not write"):
        files.OwnedFolder.claim(tmp_path / "plain")
    (tmp_path / "empty").mkdir()
    assert files.OwnedFolder.claim(tmp_path / "empty").files == set()


def test_manifest_that_points_outside_its_folder_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep\n")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / files.MANIFEST).write_text(json.dumps(["../victim.txt"]))
    with pytest.raises(files.OutputError, match="outside the folder"):
        files.OwnedFolder.claim(tmp_path / "out").clear()
    assert victim.read_text() == "keep\n"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "model.json"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with files.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk went away")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.json"]


def test_atomic_write_keeps_permissions_and_follows_symlinks(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old\n")
    os.chmod(real, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    files.write_json(link, {"a": 1})
    assert link.is_symlink() and strict_json(real.read_text()) == {"a": 1}
    assert (real.stat().st_mode & 0o777) == 0o640


@pytest.mark.slow
def test_export_past_a_file_size_limit_keeps_the_previous_file(tmp_path):
    target = tmp_path / "model.json"
    target.write_text("previous export\n")

    def limit():  # 4 kB: the document is ~20 kB, so the write fails halfway
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.RLIM_INFINITY))

    proc = subprocess.run([sys.executable, "-m", "quadmodel", "export", str(target)],
                          capture_output=True, text=True, env=ENV, cwd=REPO, preexec_fn=limit,
                          timeout=120)
    assert_refusal(proc.returncode, proc.stderr, target, "too large")
    assert target.read_text() == "previous export\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.json"]


@pytest.mark.slow
def test_no_command_changes_its_inputs(tmp_path, capsys, logs, monkeypatch):
    published = tmp_path / "published.toml"
    shutil.copyfile(PUBLISHED, published)
    inputs = [published, *logs.values()]
    before = {p: (digest(p), p.stat().st_mtime_ns) for p in inputs}
    assert run(capsys, "scorecard", "--published", published)[0] == 0
    assert run(capsys, "export", tmp_path / "m.json", "--set", "m=0.62")[0] == 0
    for log in logs.values():
        code, _, err = run(capsys, "identify", log, "--axis", "roll", "--json")
        assert code == 0, (log, err)
    after = {p: (digest(p), p.stat().st_mtime_ns) for p in inputs}
    assert after == before


# ----------------------------------------------------------------- operating-system errors


def test_export_into_a_missing_folder(tmp_path, capsys):
    target = tmp_path / "nope" / "model.json"
    code, _, err = run(capsys, "export", target)
    assert "does not exist" in assert_refusal(code, err, target, "mkdir")
    assert not (tmp_path / "nope").exists()


def test_export_onto_a_folder(tmp_path, capsys):
    code, _, err = run(capsys, "export", tmp_path)
    assert "is a folder" in assert_refusal(code, err, tmp_path)


def test_export_to_a_full_disk(capsys):
    code, _, err = run(capsys, "export", "/dev/full")
    line = assert_refusal(code, err, "/dev/full", "no space left")
    assert "free disk space" in line
    assert Path("/dev/full").is_char_device()  # written directly, never replaced


@pytest.mark.slow
def test_stdout_on_a_full_disk_is_one_line():
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "quadmodel", "export", "--set", "m=0.62",
                               "/dev/stdout"], stdout=full, stderr=subprocess.PIPE, text=True,
                              env=ENV, cwd=REPO, timeout=120)
    assert_refusal(proc.returncode, proc.stderr, "no space left")


@pytest.mark.slow
def test_stdout_closed_after_one_line_ends_quietly():
    proc = subprocess.run(["bash", "-c", f"set -o pipefail; {sys.executable} -m quadmodel "
                           "scorecard | head -1"], capture_output=True, text=True, env=ENV,
                          cwd=REPO, timeout=120)
    assert proc.stderr == ""  # no BrokenPipeError, no "Exception ignored"
    assert len(proc.stdout.splitlines()) == 1
    assert proc.returncode in (0, 141)  # 0 when the output fitted the pipe before head left


@pytest.mark.slow
def test_stdout_closed_before_the_first_write_ends_quietly():
    """``| true``, made deterministic: the reading end is closed before the command starts."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "quadmodel", "scorecard"], stdout=write,
                              stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO,
                              timeout=120)
    finally:
        os.close(write)
    assert proc.stderr == ""
    assert proc.returncode == 141  # 128 + SIGPIPE, as the shell reports for `yes | true`


def test_input_that_is_a_folder(tmp_path, capsys):
    folder = tmp_path / "flight.csv"
    folder.mkdir()
    code, _, err = run(capsys, "identify", folder)
    assert_refusal(code, err, folder)
    code, _, err = run(capsys, "scorecard", "--published", tmp_path)
    assert_refusal(code, err, tmp_path, fix=False)  # published.py's message names no fix yet


@pytest.fixture()
def unreadable(monkeypatch):
    """Make paths unreadable as for a user without permission (the tests run as root, where
    chmod does not stop a read): `open` raises PermissionError for them."""
    blocked: set[str] = set()
    real_open, real_io_open = builtins.open, io.open

    def guard(real):
        def opener(file, *args, **kwargs):
            if isinstance(file, (str, bytes, os.PathLike)) and \
                    os.path.abspath(os.fsdecode(file)) in blocked:
                raise PermissionError(errno.EACCES, "Permission denied", os.fsdecode(file))
            return real(file, *args, **kwargs)
        return opener

    monkeypatch.setattr(builtins, "open", guard(real_open))
    monkeypatch.setattr(io, "open", guard(real_io_open))
    return lambda path: blocked.add(os.path.abspath(path))


@pytest.mark.parametrize("kind", ["csv", "gz", "bbl"])
def test_unreadable_log(capsys, logs, unreadable, kind):
    unreadable(logs[kind])
    code, _, err = run(capsys, "identify", logs[kind])
    assert "ermission" in assert_refusal(code, err, logs[kind])


def test_unreadable_published_table(tmp_path, capsys, unreadable):
    table = tmp_path / "published.toml"
    shutil.copyfile(PUBLISHED, table)
    unreadable(table)
    code, _, err = run(capsys, "scorecard", "--published", table)
    assert "ermission" in assert_refusal(code, err, table, fix=False)  # see above


def test_unwritable_output(tmp_path, capsys, monkeypatch):
    def denied(prefix="", suffix="", dir=None):  # as mkstemp in a folder without write access
        raise PermissionError(errno.EACCES, "Permission denied",
                              os.path.join(dir, f"{prefix}k2j4{suffix}"))
    monkeypatch.setattr(files.tempfile, "mkstemp", denied)
    target = tmp_path / "model.json"
    code, _, err = run(capsys, "export", target)
    assert "check its permissions" in assert_refusal(code, err, target)


def test_os_error_lines_name_the_path_the_problem_and_a_fix():
    line = files.describe_os_error(FileNotFoundError(errno.ENOENT, "No such file or directory",
                                                     "in.csv"))
    assert line == "in.csv: no such file or directory; check the path (an output's folder " \
                   "must exist)"
    assert files.describe_os_error(OSError(errno.EROFS, "Read-only file system", "x")) \
        .endswith("the file system is read-only; write elsewhere")


# ------------------------------------------------------------------------ the boundary


def test_an_unexpected_exception_is_one_line_saying_bug(capsys, monkeypatch):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("division by zero")
    monkeypatch.setattr(scorecard, "scorecard", broken)
    code, _, err = run(capsys, "scorecard")
    line = assert_refusal(code, err, "ZeroDivisionError", "--debug")
    assert "bug" in line
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "scorecard"])
    with pytest.raises(ZeroDivisionError):
        main(["scorecard", "--debug"])  # also after the command


def test_debug_shows_the_traceback_of_an_input_error(tmp_path):
    with pytest.raises(QuadmodelError, match="is a folder"):
        main(["--debug", "export", str(tmp_path)])


def test_a_multi_line_package_error_is_printed_on_one_line(capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise QuadmodelError("x.csv: row 3\n  is bad;\nfix it")
    monkeypatch.setattr(scorecard, "scorecard", refuse)
    code, _, err = run(capsys, "scorecard")
    assert assert_refusal(code, err) == "error: x.csv: row 3 is bad; fix it"


def test_interrupt_exits_130_with_one_line(capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(scorecard, "scorecard", interrupted)
    code, _, err = run(capsys, "scorecard")
    assert code == 130 and err.count("\n") == 1 and "interrupted" in err


@pytest.mark.parametrize("argv, what", [
    (["identify"], "required: log"),
    (["scorecard", "--bogus"], "unrecognized arguments: --bogus"),
    (["export"], "required: file"),
    (["report", "--timeout", "-5"], "--timeout must be > 0"),
    (["report", "--timeout", "0"], "--timeout must be > 0"),
    (["report", "--timeout", "abc"], "whole number of seconds"),
    (["frobnicate"], "invalid choice"),
])
def test_usage_errors_are_usage_plus_one_error_line(capsys, argv, what):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert lines[0].startswith("usage: python -m quadmodel")
    assert all(ln.startswith((" ", "usage:")) for ln in lines[:-1]), err
    assert "error:" in lines[-1] and what in lines[-1], err
    assert sum("error:" in ln for ln in lines) == 1


# ------------------------------------------------------------------------ strict JSON


def test_scorecard_json_is_strict_for_non_finite_values(capsys, monkeypatch):
    # A stable design can still give a value that is not finite (no crossover, never settles)
    row = scorecard.Row(id="x", source="Fig. 8.8", quantity="margin", unit="deg",
                        evidence="independent", published=[1.0, 2.0],
                        computed=[float("nan"), float("inf")], tolerance=0.5,
                        input_tolerance=0.0, widened=False, tolerance_basis="rounding",
                        verdict="deviates", expected="match", note="n", max_error=float("-inf"))
    monkeypatch.setattr(scorecard, "scorecard", lambda *a, **k: [row])
    for argv in (["scorecard", "--json"], ["scorecard", "--json", "--check"]):
        code, out, err = run(capsys, *argv)
        assert "NaN" not in out and "Infinity" not in out
        (data,) = strict_json(out)
        assert data["computed"] == [None, None] and data["max_error"] is None


def test_identify_and_export_json_are_strict(tmp_path, capsys, logs):
    code, out, err = run(capsys, "identify", logs["csv"], "--axis", "roll", "--order", "1",
                         "--json")
    assert code == 0, err
    (fit,) = strict_json(out)
    assert fit["natural_frequency"] is None  # a first-order fit has none: null, not NaN
    assert run(capsys, "export", tmp_path / "m.json")[0] == 0
    assert strict_json((tmp_path / "m.json").read_text())["T"] > 0


def test_dumps_json_turns_every_non_finite_into_null():
    import numpy as np
    import pandas as pd

    value = {"a": float("nan"), "b": [np.inf, -np.inf, np.float64(2.5)], "c": 1 + 2j,
             "d": np.array([1.0, np.nan]), "e": (np.int64(3), np.bool_(True)),
             "f": pd.DataFrame({"x": [1.0, np.nan]}).to_dict(orient="records")}
    assert strict_json(files.dumps_json(value)) == {
        "a": None, "b": [None, None, 2.5], "c": {"re": 1.0, "im": 2.0}, "d": [1.0, None],
        "e": [3, True], "f": [{"x": 1.0}, {"x": None}]}


# ------------------------------------------------------------------------ small lies


def test_plot_without_an_image_extension_is_refused_before_the_fit(tmp_path, capsys, logs,
                                                                  monkeypatch):
    from quadmodel.identification import sysid

    def no_fit(*args, **kwargs):
        raise AssertionError("the path must be checked before fitting")
    monkeypatch.setattr(sysid, "fit_columns", no_fit)
    target = tmp_path / "plot_noext"
    code, _, err = run(capsys, "identify", logs["csv"], "--plot", target)
    assert "plot_noext.png" in assert_refusal(code, err, target, "no extension")
    code, _, err = run(capsys, "identify", logs["csv"], "--plot", tmp_path / "plot.docx")
    assert_refusal(code, err, "plot.docx", "unknown image type .docx")
    code, _, err = run(capsys, "identify", logs["csv"], "--plot", tmp_path / "no" / "p.png")
    assert_refusal(code, err, tmp_path / "no", "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_plot_says_the_path_it_wrote(tmp_path, capsys, logs):
    target = tmp_path / "roll.png"
    code, out, err = run(capsys, "identify", logs["csv"], "--axis", "roll", "--plot", target)
    assert code == 0, err
    assert out.strip().splitlines()[-1] == f"wrote {target}"
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["roll.png"]
    plt.close("all")


def test_save_figure_writes_the_format_of_its_extension(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    assert files.save_figure(fig, tmp_path / "f.pdf").read_bytes()[:5] == b"%PDF-"
    assert b"<svg" in files.save_figure(fig, tmp_path / "f.svg").read_bytes()[:400]
    plt.close(fig)


def test_build_report_rejects_a_non_positive_timeout(tmp_path):
    with pytest.raises(QuadmodelError, match="timeout -5: must be a whole number of seconds > 0"):
        report.build_report(tmp_path, tmp_path / "out", pdf=False, timeout=-5)


@pytest.mark.slow
def test_broken_notebook_names_its_file_and_cell(tmp_path, capsys, fake_mathjax):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    nb = notebook(nbs / "07-broken.ipynb", "x = 1", "raise ValueError('boom-marker')")
    before = digest(nb)
    code, _, err = run(capsys, "report", "--no-pdf", "--notebooks", nbs, "--out",
                       tmp_path / "out")
    line = assert_refusal(code, err, nb, "cell 3 of 3", "ValueError: boom-marker")
    assert "raise ValueError" in line  # the cell's first line
    assert digest(nb) == before


def test_notebook_that_is_not_json_names_its_file(tmp_path, capsys, fake_mathjax):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    bad = nbs / "03-bad.ipynb"
    bad.write_text('{"cells": [')
    code, _, err = run(capsys, "report", "--no-pdf", "--notebooks", nbs, "--out",
                       tmp_path / "out")
    assert "not a readable notebook" in assert_refusal(code, err, bad)
    assert bad.read_text() == '{"cells": ['
