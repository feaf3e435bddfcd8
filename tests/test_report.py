"""Report build (quadmodel.report and its steps report_chapters, report_execution,
report_html, report_pdf): ordering, execution, offline HTML, PDF.

Uses small throw-away notebooks in pytest's tmp_path.  One HTML-only build is shared by most
tests (a few kernel start-ups in total); the PDF test runs only where xelatex is installed.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("nbclient")
pytest.importorskip("nbconvert")
pytest.importorskip("ipykernel")

from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook  # noqa: E402

from quadmodel import (report, report_chapters, report_execution,  # noqa: E402
                       report_html, report_pdf)

HAVE_XELATEX = all(shutil.which(t) for t in ("xelatex", "xdvipdfmx", "pandoc"))
REAL_MATHJAX = report_html.MATHJAX_DIR / "MathJax.js"


def write_nb(path: Path, cells) -> Path:
    nb = new_notebook()
    nb.cells = cells
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    nbformat.write(nb, path)
    return path


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


MATH_MD = (
    "# 3 Kinematics\n\nRoll φ, pitch θ, and $\\psi$ inline.\n\n"
    "$$\n\\begin{aligned}\n\\dot{x} &= A x + B u \\\\\n y &= C x\n\\end{aligned}\n$$\n\n"
    "## 3.1 Frames\n\n![roll](../figures/t03-roll.png)\n\n"
    "## Notes without a number\n\nText.\n\n## 3.4 Observer\n\nText.\n\n"
    "### 3.4.2 Observer poles\n\nText.\n"
)


@pytest.fixture(scope="session")
def fake_mathjax(tmp_path_factory) -> Path:
    """A stand-in for Debian's libjs-mathjax with the layout the build copies."""
    root = tmp_path_factory.mktemp("mathjax-src")
    for rel in report_html.MATHJAX_SUBSET:
        target = root / rel
        if rel.endswith(".js"):
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text("/* fake */\n")
        else:
            target.mkdir(parents=True, exist_ok=True)
            (target / "placeholder.js").write_text("/* fake */\n")
    (root / "unpacked").mkdir()
    (root / "unpacked" / "MathJax.js").write_text("/* not copied */\n")
    return root


FIGURE_CELL = ("import matplotlib.pyplot as plt\nfrom quadmodel import plotting\n"
               "fig, ax = plt.subplots(figsize=(3, 2))\nax.plot([0, 1], [0, 1])\n"
               "plotting.figure(fig, '{name}', '{caption}', number={number}, "
               "folder='../figures')")


@pytest.fixture(scope="session")
def project(tmp_path_factory, fake_mathjax):
    """notebooks/ with three chapters and a draft, built to HTML only (no TeX needed)."""
    root = tmp_path_factory.mktemp("project")
    nbs = root / "notebooks"
    nbs.mkdir()
    (root / "figures").mkdir()
    # The kernel compares its interpreter and folder with the expected ones and prints the
    # verdicts only: the report refuses outputs that print paths (build_leftovers).
    write_nb(nbs / "10-ten.ipynb", [
        new_markdown_cell("# Ten\n\nText with $\\omega_n$."),
        new_code_cell("import os, sys\nprint(os.environ.get('MPLBACKEND'))\n"
                      f"print('interpreter', os.path.realpath(sys.executable) == "
                      f"{os.path.realpath(sys.executable)!r})\n"
                      f"print('folder', os.getcwd() == {str(nbs.resolve())!r})"),
    ])
    write_nb(nbs / "03-three.ipynb", [
        new_code_cell(
            "import matplotlib.pyplot as plt\nfig, ax = plt.subplots()\nax.plot([0, 1], [1, 0])\n"
            "fig.savefig('../figures/t03-roll.png', dpi=50)\nplt.show()"),
        new_markdown_cell(MATH_MD),
        new_code_cell(FIGURE_CELL.format(name="t03-pitch", caption="Pitch θ of k_T at 5 %",
                                         number="'3.2'")),
        new_code_cell(FIGURE_CELL.format(name="t03-new", caption="A new view of K_s[z, v3]",
                                         number=None)),
        new_code_cell("import pandas as pd\n"
                      "pd.DataFrame({'k_T': [1.5, 2.0], 'omega_max': [800, 900]})"),
    ])
    write_nb(nbs / "A-appendix.ipynb", [
        new_markdown_cell("# Appendix A: Data\n\nSee $\\alpha$.\n\n## A.2 Polynomial relation"),
        new_code_cell("print('appendix ran')"),
    ])
    write_nb(nbs / "_draft.ipynb", [new_code_cell("raise RuntimeError('drafts are not built')")])
    before = {p.name: digest(p) for p in nbs.glob("*.ipynb")}
    lines: list[str] = []
    result = report.build_report(nbs, root / "build", pdf=False, timeout=120,
                                 mathjax_dir=fake_mathjax, log=lines.append)
    return {"root": root, "notebooks": nbs, "result": result, "log": lines, "before": before}


def executed(project, name):
    return nbformat.read(project["root"] / "build" / "executed" / name, as_version=4)


def outputs_text(nb, cell_index):
    return "".join(o.get("text", "") for o in nb.cells[cell_index].outputs)


# ------------------------------------------------------------------------------ ordering


def test_chapter_order_numeric_then_appendices():
    names = ["A-appendix.ipynb", "16-conclusion.ipynb", "05-nonlinearities.ipynb",
             "B-data.ipynb", "notes.ipynb", "03-first-principles.ipynb", "10-control.ipynb"]
    ordered = sorted(names, key=report_chapters.chapter_sort_key)
    assert ordered == ["03-first-principles.ipynb", "05-nonlinearities.ipynb",
                       "10-control.ipynb", "16-conclusion.ipynb", "A-appendix.ipynb",
                       "B-data.ipynb", "notes.ipynb"]


@pytest.mark.slow
def test_find_notebooks_skips_drafts_and_orders(project):
    found = [p.name for p in report_chapters.find_notebooks(project["notebooks"])]
    assert found == ["03-three.ipynb", "10-ten.ipynb", "A-appendix.ipynb"]


def test_heading_numbers_are_not_printed_twice():
    ch3 = report_chapters.chapter_of("03-first-principles.ipynb")
    app = report_chapters.chapter_of("A-appendix.ipynb")
    assert report_chapters.strip_own_number("3 First principles", ch3) == "First principles"
    assert report_chapters.strip_own_number("Chapter 3: First principles", ch3) == "First principles"
    assert report_chapters.strip_own_number("3D geometry", ch3) == "3D geometry"
    assert report_chapters.strip_own_number("Appendix A: Thrust", app) == "Thrust"
    assert report_chapters.strip_own_number("A model of thrust", app) == "A model of thrust"
    split = report_chapters.split_section_number
    assert split("11.3 Observer") == ("11.3", "Observer")
    assert split("A.2. Polynomial relation") == ("A.2", "Polynomial relation")
    assert split("3.4.1 Poles") == ("3.4.1", "Poles")
    assert split("3D geometry") == (None, "3D geometry")
    assert split("2 Frames") == (None, "2 Frames")  # a chapter number is no section number


def test_combined_book_numbers_chapters_like_the_files():
    ch3 = report_chapters.chapter_of("03-x.ipynb")
    ch_a = report_chapters.chapter_of("A-y.ipynb")
    nb3, nb_a = new_notebook(), new_notebook()
    nb3.cells = [new_markdown_cell("# 3 Kinematics\n\n## 3.3 Frames\n\n# Second top heading\n\n"
                                   "### 3.3.2 Sub\n\n#### 3.3.2.1 Deep")]
    nb_a.cells = [new_code_cell("x = 1")]  # no heading: gets one from the file name
    book = report_pdf.combine_notebooks([(ch3, nb3), (ch_a, nb_a)])
    raw = [c.source for c in book.cells if c.cell_type == "raw"]
    assert raw == ["\\setcounter{chapter}{2}", "\\appendix", "\\setcounter{chapter}{0}"]
    md = [c.source for c in book.cells if c.cell_type == "markdown"]
    # the original's typed numbers are set, not counted; headings without one unnumbered
    assert md[0] == ("# Kinematics\n\n\\QMnumber{section}{3.3}\n\n## Frames\n\n"
                     "## Second top heading {.unnumbered}\n\n"
                     "\\QMnumber{subsection}{3.3.2}\n\n### Sub\n\n"
                     "#### 3.3.2.1 Deep {.unnumbered}")
    assert md[1] == "# Y"
    assert nb3.cells[0].source.startswith("# 3 Kinematics")  # inputs untouched


def test_headings_printed_by_code_are_numbered_like_markdown_cells():
    # Appendix B prints "## Chapter 3" from code: without its own number it must be
    # unnumbered, not LaTeX's count (nor the last number a \QMnumber set)
    ch_b = report_chapters.chapter_of("B-x.ipynb")
    nb = new_notebook()
    cell = new_code_cell("display(Markdown(...))")
    cell.outputs = [nbformat.v4.new_output("display_data", data={
        "text/markdown": "## Chapter 3\n\n3 entries.\n\n## B.2 Values", "text/plain": "md"})]
    nb.cells = [new_markdown_cell("# Scorecard"), cell]
    book = report_pdf.combine_notebooks([(ch_b, nb)])
    out = [c for c in book.cells if c.cell_type == "code"][0].outputs[0].data["text/markdown"]
    assert out == ("## Chapter 3 {.unnumbered}\n\n3 entries.\n\n"
                   "\\QMnumber{section}{B.2}\n\n## Values")
    assert cell.outputs[0].data["text/markdown"].startswith("## Chapter 3\n")  # untouched


# ------------------------------------------------------------------------------ execution


@pytest.mark.slow
def test_sources_unchanged_and_drafts_not_run(project):
    after = {p.name: digest(p) for p in project["notebooks"].glob("*.ipynb")}
    assert after == project["before"]
    assert not (project["root"] / "build" / "executed" / "_draft.ipynb").exists()


@pytest.mark.slow
def test_times_printed_per_notebook(project):
    log = "\n".join(project["log"])
    for name in ("03-three.ipynb", "10-ten.ipynb", "A-appendix.ipynb", "notebooks", "total"):
        assert re.search(rf"^  {re.escape(name)}\s+\d+\.\d s", log, re.M), log


@pytest.mark.slow
def test_kernel_environment(project):
    nb = executed(project, "10-ten.ipynb")
    # the venv's interpreter (not another python), started in the notebook's folder
    assert outputs_text(nb, 1).splitlines() == ["Agg", "interpreter True", "folder True"]
    assert (project["root"] / "figures" / "t03-roll.png").is_file()


@pytest.mark.slow
def test_outputs_have_figures_tables_and_no_timing(project):
    nb = executed(project, "03-three.ipynb")
    for cell in nb.cells:
        assert "execution" not in cell.metadata  # record_timing=False
    assert any("image/png" in o.get("data", {}) for o in nb.cells[0].outputs), \
        "MPLBACKEND=Agg must not stop inline figures"
    data = nb.cells[4].outputs[0]["data"]
    assert "<table" in data["text/html"]
    assert r"k\_T" in data["text/latex"] and r"omega\_max" in data["text/latex"]
    assert "\\begin{longtable}{lrr}" in data["text/latex"]  # fits: one table


@pytest.mark.slow
def test_execution_is_deterministic(project):
    path = project["notebooks"] / "03-three.ipynb"
    again = report_execution.execute_notebook(path, timeout=120)
    first = executed(project, "03-three.ipynb")
    again = report_chapters.number_figures(again, report_chapters.chapter_of(path))
    assert nbformat.writes(again) == nbformat.writes(first)


def _figure_outputs(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
            if o.get("metadata", {}).get("quadmodel", {}).get("figure")]


@pytest.mark.slow
def test_figures_carry_the_originals_numbers_and_new_ones_follow(project):
    # chapter 3 of the original has Figures 3.1-3.3 (data/original_figures.toml)
    nb = executed(project, "03-three.ipynb")
    kept, new = _figure_outputs(nb)
    assert kept.metadata["quadmodel"]["figure"]["number"] == "3.2"
    assert not kept.metadata["quadmodel"]["figure"]["new"]
    assert new.metadata["quadmodel"]["figure"]["number"] == "3.4"
    assert new.metadata["quadmodel"]["figure"]["new"]
    assert new.data["text/plain"] == "Figure 3.4 (new): A new view of K_s[z, v3]"
    assert "<b>Figure 3.4</b> (<em>new</em>): A new view of K_s[z, v3]</figcaption>" in new.data["text/html"]
    assert kept.data["text/plain"] == "Figure 3.2: Pitch θ of k_T at 5 %"
    assert len(nb.cells[2].outputs) == 1  # closed: the figure is not shown a second time
    assert (project["root"] / "figures" / "t03-new.png").is_file()
    page = (project["result"].html_dir / "03-three.html").read_text(encoding="utf-8")
    assert "<figcaption" in page and "<b>Figure 3.2</b>: Pitch θ of k_T at 5 %" in page
    assert "<b>Figure 3.4</b> (<em>new</em>)" in page
    # the notebook source is not touched by the numbering
    src = nbformat.read(project["notebooks"] / "03-three.ipynb", as_version=4)
    assert not any(c.get("outputs") for c in src.cells)


@pytest.mark.slow
def test_failing_cell_names_notebook_and_cell(tmp_path):
    path = write_nb(tmp_path / "07-broken.ipynb", [
        new_code_cell("x = 1"),
        new_code_cell("raise ValueError('boom-marker')"),
        new_code_cell("y = 2"),
    ])
    before = digest(path)
    with pytest.raises(report_execution.NotebookExecutionError) as info:
        report_execution.execute_notebook(path, timeout=60)
    msg = str(info.value)
    assert "07-broken.ipynb" in msg
    assert "cell 2 of 3" in msg
    assert "boom-marker" in msg
    assert digest(path) == before


@pytest.mark.slow
def test_parallel_build_gives_the_notebooks_of_a_sequential_one(project, fake_mathjax,
                                                               tmp_path):
    # The shared build ran two notebooks at a time (the default); one after another must
    # give the same executed files, byte for byte.
    one = report.build_report(project["notebooks"], tmp_path / "build", pdf=False, timeout=120,
                              mathjax_dir=fake_mathjax, jobs=1, log=lambda line: None)
    names = sorted(p.name for p in (project["root"] / "build" / "executed").glob("*.ipynb"))
    assert names == ["03-three.ipynb", "10-ten.ipynb", "A-appendix.ipynb"]
    for name in names:
        assert (tmp_path / "build" / "executed" / name).read_text(encoding="utf-8") == \
            (project["root"] / "build" / "executed" / name).read_text(encoding="utf-8"), name
    assert [p.name for p in one.pages] == [p.name for p in project["result"].pages]


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True, "2"])
def test_build_refuses_bad_jobs(tmp_path, jobs):
    with pytest.raises(report_chapters.ReportError, match="jobs"):
        report.build_report(tmp_path, tmp_path / "build", pdf=False, jobs=jobs)


@pytest.mark.slow
def test_failing_notebook_of_a_parallel_build_named_with_its_cell(tmp_path, fake_mathjax):
    nbs = tmp_path / "notebooks"
    nbs.mkdir()
    write_nb(nbs / "03-fine.ipynb", [new_code_cell("print('fine')")])
    write_nb(nbs / "07-broken.ipynb", [
        new_code_cell("x = 1"),
        new_code_cell("raise ValueError('boom-marker')"),
    ])
    write_nb(nbs / "08-leaky.ipynb", [new_code_cell("print('took 3.2 s')")])
    with pytest.raises(report_execution.NotebookExecutionError) as info:
        report.build_report(nbs, tmp_path / "build", pdf=False, timeout=60, jobs=2,
                            mathjax_dir=fake_mathjax, log=lambda line: None)
    msg = str(info.value)
    assert "07-broken.ipynb: cell 2 of 2 failed" in msg and "boom-marker" in msg
    assert "also failed: 08-leaky.ipynb" in msg  # the other notebook's leftovers
    assert not list((tmp_path / "build" / "executed").glob("*.ipynb"))
    assert not (tmp_path / "build" / "html").exists()
    (nbs / "07-broken.ipynb").unlink()
    with pytest.raises(report_execution.NotebookLeftoversError,
                       match=r"08-leaky.ipynb: prints build leftovers.*cell 1, stdout, timing"):
        report.build_report(nbs, tmp_path / "build", pdf=False, timeout=60, jobs=2,
                            mathjax_dir=fake_mathjax, log=lambda line: None)


def test_main_without_xelatex_fails_fast(tmp_path, monkeypatch, capsys):
    nbs = tmp_path / "notebooks"
    nbs.mkdir()
    write_nb(nbs / "03-x.ipynb", [new_code_cell("raise SystemExit('must not be executed')")])
    real_which = shutil.which
    monkeypatch.setattr(report_pdf.shutil, "which",
                        lambda name, *a, **k: None if name == "xelatex" else real_which(name))
    args = argparse.Namespace(notebooks=str(nbs), out=str(tmp_path / "build"), timeout=60,
                              no_pdf=False)
    assert report.main(args) != 0
    err = capsys.readouterr().err
    assert "xelatex" in err and "make report" in err
    assert not (tmp_path / "build" / "executed").exists()  # failed before running anything


# ------------------------------------------------------------------------------ HTML


@pytest.mark.slow
def test_index_lists_sections_with_the_originals_numbers(project):
    text = (project["result"].html_dir / "index.html").read_text(encoding="utf-8")
    secs = re.findall(r'<span class="number">([^<]*)</span> <a href="([^"]+)">([^<]+)</a>', text)
    assert ("3.4", "03-three.html#3.4-Observer", "Observer") in secs
    assert ("A.2", "A-appendix.html#A.2-Polynomial-relation", "Polynomial relation") in secs
    assert ("", "03-three.html#Notes-without-a-number", "Notes without a number") in secs
    assert not any(title == "Observer poles" for *_, title in secs)  # sections only, as the PDF
    page = (project["result"].html_dir / "03-three.html").read_text(encoding="utf-8")
    assert 'id="3.4-Observer"' in page  # the link's target


@pytest.mark.slow
def test_index_lists_chapters_in_order_with_headings(project):
    index = project["result"].index
    text = index.read_text(encoding="utf-8")
    assert report_chapters.TITLE in text
    hrefs = re.findall(r'<a href="([^"]+\.html)">([^<]*)</a>', text)
    assert hrefs == [("03-three.html", "Kinematics"), ("10-ten.html", "Ten"),
                     ("A-appendix.html", "Data")]
    for href, _ in hrefs:
        assert (index.parent / href).is_file()
    assert report.PDF_NAME not in text  # pdf=False: no link to a PDF that does not exist


@pytest.mark.slow
def test_html_uses_local_mathjax_only(project):
    html_dir = project["result"].html_dir
    for page in [project["result"].index, *project["result"].pages]:
        text = page.read_text(encoding="utf-8")
        srcs = re.findall(r'<script[^>]*\ssrc="([^"]+)"', text)
        assert srcs, page
        for src in srcs:
            assert not re.match(r"(https?:)?//", src), f"{page.name} loads {src}"
        no_data = re.sub(r"data:[a-z/+]+;base64,[A-Za-z0-9+/=]+", "", text)
        assert "cdn" not in no_data.lower()
        assert not re.search(r"https?://[^\s\"']*mathjax", no_data, re.I)
        mathjax = [s for s in srcs if "MathJax.js" in s]
        assert mathjax == ["mathjax/MathJax.js?config=TeX-AMS_CHTML-full,Safe"]
    assert (html_dir / "mathjax" / "MathJax.js").is_file()
    assert (html_dir / "mathjax" / "config" / "TeX-AMS_CHTML-full.js").is_file()
    assert not (html_dir / "mathjax" / "unpacked").exists()  # only the subset is copied


@pytest.mark.slow
def test_html_page_has_math_code_and_embedded_images(project):
    page = project["result"].html_dir / "03-three.html"
    text = page.read_text(encoding="utf-8")
    assert "\\begin{aligned}" in text  # left for MathJax to typeset
    assert "savefig" in text and "t03-roll.png" in text  # code cells are shown
    imgs = re.findall(r'<img[^>]*\ssrc="([^"]+)"', text)
    assert len(imgs) >= 2  # the inline output and the markdown image
    assert all(src.startswith("data:image/png;base64,") for src in imgs), imgs
    assert 'href="10-ten.html"' in text  # next-chapter link
    assert '"3." + n' in text  # equation numbers (3.1), (3.2) as in the PDF


@pytest.mark.skipif(not REAL_MATHJAX.is_file(), reason="Debian libjs-mathjax not installed")
def test_mathjax_subset_has_what_the_pages_load(tmp_path):
    dest = report_html.copy_mathjax(tmp_path / "mathjax", report_html.MATHJAX_DIR)
    # files MathJax 2.7 CommonHTML fetched when rendering the report's pages in Chromium
    for rel in ["MathJax.js", "config/TeX-AMS_CHTML-full.js", "config/Safe.js",
                "extensions/Safe.js", "extensions/TeX/boldsymbol.js",
                "jax/element/mml/optable/GreekAndCoptic.js",
                "jax/output/CommonHTML/autoload/multiline.js",
                "jax/output/CommonHTML/fonts/TeX/fontdata.js",
                "jax/output/CommonHTML/fonts/TeX/Math-BoldItalic.js",
                "fonts/HTML-CSS/TeX/woff/MathJax_Main-Regular.woff",
                "fonts/HTML-CSS/TeX/woff/MathJax_Math-Italic.woff"]:
        assert (dest / rel).is_file(), rel
    size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    assert size < 5e6


# ------------------------------------------------------------------------------ PDF


def test_index_links_the_pdf_when_built(tmp_path):
    entries = [{"href": "03-x.html", "caption": "Chapter 3", "title": "X", "notebook": "03-x"}]
    text = report_html.render_index(entries, f"../{report.PDF_NAME}", "mathjax/MathJax.js", "")
    assert f'href="../{report.PDF_NAME}"' in text
    # the title-page credits are HTML on the page, not escaped markup shown as text
    assert '<div class="front">' in text and "&lt;div" not in text and "09gr830" in text


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_XELATEX, reason="xelatex/pandoc not installed (make sysdeps)")
def test_pdf_has_toc_chapters_and_typeset_math(project, tmp_path):
    # the PDF step of build_report, on the notebooks the shared build executed
    chapters = [(report_chapters.chapter_of(p), executed(project, p.name))
                for p in report_chapters.find_notebooks(project["notebooks"])]
    extra = new_code_cell("x = 'a deliberately long line ' * 8  # " + "wrap " * 20)
    chapters[0][1].cells.append(extra)
    book = report_pdf.combine_notebooks(chapters)
    tex_path = report_pdf.export_latex(book, project["notebooks"], tmp_path / "latex", "today",
                                       with_code=True)  # the long code line must wrap
    pdf = report_pdf.run_xelatex(tex_path, texinputs=[project["notebooks"]])
    assert pdf.read_bytes().startswith(b"%PDF")
    tex = tex_path.read_text(encoding="utf-8")
    assert "\\tableofcontents" in tex and "a4paper" in tex
    assert "\\chapter{Kinematics}" in tex and "\\chapter{Data}" in tex
    assert "\\begin{aligned}" in tex
    assert r"k\_T" in tex and "\\begin{longtable}" in tex  # DataFrame as a table, escaped
    assert "deliberately" in tex  # with_code: inputs printed
    assert "\\listoffigures" in tex
    # an unnumbered section's contents entry has an empty number box: its title lines up
    toc = tex_path.with_suffix(".toc").read_text(encoding="utf-8")
    assert re.search(r"\\numberline \{\}Notes without a number", toc), toc
    assert re.search(r"\\QMfigure\{[^}]+\.png\}\{3\.2\}\{Pitch θ of k\\_T at 5 \\%\}\{0\}", tex)
    assert re.search(r"\\QMfigure\{[^}]+\.png\}\{3\.4\}\{A new view of K\\_s\[z, v3\]\}\{1\}", tex)
    if shutil.which("pdftotext"):
        text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                              text=True, check=True).stdout
        assert "Contents" in text
        assert re.search(r"3\s+Kinematics", text) and re.search(r"10\s+Ten", text)
        assert re.search(r"A\s+Data", text) and "Appendix A" in text
        assert "φ" in text and "θ" in text  # Unicode Greek kept (DejaVu fonts)
        assert "$" not in text and "\\begin" not in text  # math typeset, not raw
        assert "3.1 3.1" not in text and re.search(r"3\.1\s+Frames", text)
        # the original's numbers in the text and the contents, not LaTeX's count (3.3, A.1)
        assert len(re.findall(r"3\.4\s+Observer", text)) == 2  # contents and heading
        assert re.search(r"3\.4\.2\s+Observer poles", text)
        assert len(re.findall(r"A\.2\s+Polynomial relation", text)) == 2
        assert not re.search(r"3\.[23]\s+(Notes|Observer)|A\.1\s+Polynomial", text)
        assert re.search(r"\n\s*Notes without a number\s+\.", text)  # in contents, no number
        assert "List of Figures" in text
        assert re.search(r"Figure 3\.2: Pitch θ of k_T at 5 %", text)
        assert re.search(r"Figure 3\.4 \(new\): A new view of K_s\[z, v3\]", text)
        assert re.search(r"3\.4\s+A new view of K_s\[z, v3\] \(new\)", text)  # its list-of-figures entry
    if shutil.which("pdfinfo"):
        info = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True).stdout
        assert "(A4)" in info


# ------------------------------------------------------------------------------ PDF content


def _code_notebook():
    nb = new_notebook()
    cell = new_code_cell("hidden_input_marker = 41 + 1\nprint(hidden_input_marker)",
                         execution_count=3)
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="shown output 42\n"),
                    nbformat.v4.new_output("execute_result", execution_count=3,
                                           data={"text/plain": "'shown result'"})]
    nb.cells = [new_markdown_cell("# Chapter\n\nProse."), cell]
    return nb


def test_pdf_leaves_code_inputs_and_prompts_out_by_default():
    body, _ = report_pdf.latex_exporter().from_notebook_node(_code_notebook())
    assert "shown output 42" in body and "shown result" in body  # outputs stay
    assert "hidden" not in body  # the input is gone ...
    assert "\\prompt{In}" not in body and "\\prompt{Out}" not in body  # ... with its prompts
    body, _ = report_pdf.latex_exporter(with_code=True).from_notebook_node(_code_notebook())
    assert "hidden" in body and "\\prompt{In}" in body and "\\prompt{Out}" in body
    assert "shown output 42" in body


def test_with_code_option_reaches_the_pdf_step(monkeypatch):
    from quadmodel.__main__ import build_parser

    seen = []
    monkeypatch.setattr(report, "build_report", lambda *a, **kw: seen.append(kw["with_code"]))
    for argv, expected in ((["report"], False), (["report", "--with-code"], True)):
        args = build_parser().parse_args(argv)
        assert report.main(args) == 0
        assert seen[-1] is expected


WIDE_TABLE = (
    "import numpy as np, pandas as pd\n"
    "rng = np.random.default_rng(0)\n"
    "wide = pd.DataFrame(rng.normal(size=(200, 30)) * 1000,\n"
    "                    columns=[f'column_name_{j:02d}' for j in range(30)])\n"
    "wide['note'] = 'a long note of several words that has to wrap in its cell ' * 2\n"
    "wide"
)

# Nine columns of short numbers, like the scorecard's compact rows: counted at 0.66 em a
# character it is wider than an 8 pt line; measured with DejaVu Serif's advance widths it is
# 0.97 of a 9 pt line (457 pt estimated, 457 pt typeset by xelatex).
COMPACT_TABLE = (
    "import numpy as np, pandas as pd\n"
    "rng = np.random.default_rng(1)\n"
    "compact = pd.DataFrame(np.round(rng.normal(size=(6, 9)) * 100, 3),\n"
    "    index=pd.Index(['pitch θ', 'roll φ', 'yaw ψ', 'height z', 'x', 'y'], name='loop'),\n"
    "    columns=['ω_n rad/s', 'ζ', 't_r [s]', 'M_p [%]', 't_s [s]', 'GM [dB]', 'PM [deg]',\n"
    "             'report', 'dev. [%]'])\n"
    "compact.iloc[0, 0] = -123.456\n"
    "compact"
)
# The scorecard's full rows: two text columns beside six short ones, wrapped narrower than
# their 20 em paragraphs so that the table fits the line instead of being split.
SCORECARD_ROWS = (
    "rows = pd.DataFrame({'source': ['ch. 8.1.2 (Fig. 8.3)', 'eq. 11.30'],\n"
    "    'quantity': ['phase of H_psi at 10 Hz (approx -60 deg at 10 Hz) read off the plot',\n"
    "                 'discrete poles of the LQ loop with observer, sixteen printed values'],\n"
    "    'evidence': ['arithmetic', 'recomputed'], 'published': [-60.0, 0.87],\n"
    "    'computed': [-155.382, 0.8712], 'tolerance': [5.0, 0.01],\n"
    "    'widened': [True, False], 'verdict': ['deviates', 'reproduces']})\n"
    "rows"
)
FORTY_COLUMNS = (
    "pd.DataFrame(np.round(rng.normal(size=(5, 40)) * 100, 2),\n"
    "             columns=[f'c{j:02d}' for j in range(40)])"
)


def _cell_latex(nb, source):
    cell = next(c for c in nb.cells if c.source == source)
    return cell.outputs[0]["data"]["text/latex"]


@pytest.fixture(scope="module")
def wide_table_latex(tmp_path_factory):
    """The text/latex output of a 200 x 31 DataFrame, executed with the report's kernel."""
    folder = tmp_path_factory.mktemp("wide")
    path = write_nb(folder / "wide.ipynb", [new_code_cell(WIDE_TABLE),
                                            new_code_cell("np.arange(1500)"),
                                            new_code_cell(COMPACT_TABLE),
                                            new_code_cell(FORTY_COLUMNS),
                                            new_code_cell(SCORECARD_ROWS)])
    nb = report_execution.execute_notebook(path, timeout=120)
    return nb, nb.cells[0].outputs[0]["data"]["text/latex"]


@pytest.mark.slow
def test_wide_long_table_is_longtable_never_below_footnotesize(wide_table_latex):
    _, tex = wide_table_latex
    assert "adjustbox" not in tex and "resizebox" not in tex and "scalebox" not in tex
    assert not re.search(r"\\(scriptsize|tiny)\b", tex)
    assert set(re.findall(r"\\(small|footnotesize|normalsize)\b", tex)) == {"footnotesize"}
    tables = re.findall(r"\\begin\{longtable\}\{([^\n]*)\}\n(.*?)\\end\{longtable\}",
                        tex, re.S)
    assert len(tables) >= 3  # too wide for one line: column groups
    headers = " ".join(re.search(r"\\toprule\n(.*?)\\\\", t[1]).group(1) for t in tables)
    for j in range(30):  # every column printed once, none replaced by "..."
        assert headers.count(f"column\\_name\\_{j:02d}") == 1
    assert "..." not in tex
    for _, rows in tables:  # every group has all 200 rows, the index repeated
        assert re.search(r"^0 & ", rows, re.M) and re.search(r"^199 & ", rows, re.M)
    assert any("p{" in spec for spec, _ in tables)  # the long note wraps
    assert "columns 1--" in tex and "of 31" in tex


@pytest.mark.slow
def test_table_that_fits_the_line_is_not_split(wide_table_latex):
    nb, _ = wide_table_latex
    tex = _cell_latex(nb, COMPACT_TABLE)
    assert tex.count("\\begin{longtable}") == 1 and "columns 1" not in tex
    assert re.search(r"\\(small|footnotesize)\b", tex)
    assert "-123.456" in tex and "dev. [\\%]" in tex and "pitch θ" in tex


@pytest.mark.slow
def test_long_text_column_wraps_narrower_instead_of_splitting(wide_table_latex):
    nb, _ = wide_table_latex
    tex = _cell_latex(nb, SCORECARD_ROWS)
    assert tex.count("\\begin{longtable}") == 1 and "columns 1" not in tex
    widths = [float(w) for w in re.findall(r"p\{([\d.]+)em\}", tex)]
    assert len(widths) == 2 and all(8.0 <= w < 20.0 for w in widths)  # source, quantity
    assert "ch. 8.1.2 (Fig. 8.3)" in tex and "reproduces" in tex


@pytest.mark.slow
def test_table_wider_than_the_line_is_split_into_column_groups(wide_table_latex):
    nb, _ = wide_table_latex
    tex = _cell_latex(nb, FORTY_COLUMNS)
    assert set(re.findall(r"\\(small|footnotesize|normalsize)\b", tex)) == {"footnotesize"}
    tables = re.findall(r"\\begin\{longtable\}\{[^\n]*\}\n(.*?)\\end\{longtable\}", tex, re.S)
    assert 2 <= len(tables) <= 4  # about 19 columns of "-123.45" fit an 8 pt line
    headers = " ".join(re.search(r"\\toprule\n(.*?)\\\\", t).group(1) for t in tables)
    assert all(headers.count(f"c{j:02d}") == 1 for j in range(40))
    assert "columns 1--" in tex and tex.count("of 40") == len(tables)


@pytest.mark.slow
def test_long_vectors_are_printed_whole(wide_table_latex):
    nb, _ = wide_table_latex
    text = nb.cells[1].outputs[0]["data"]["text/plain"]
    assert "..." not in text and ", 1234," in text and "1499])" in text


@pytest.mark.slow
@pytest.mark.skipif(not (HAVE_XELATEX and shutil.which("pdftotext")),
                    reason="xelatex/pandoc/pdftotext not installed (make sysdeps)")
def test_wide_table_typesets_at_8pt_or_more_inside_the_margins(wide_table_latex, tmp_path):
    nb, _ = wide_table_latex
    nb.cells.insert(0, new_markdown_cell("# Tables"))
    for terms in (11, 16):  # 1.1 and 1.6 line widths of math: shrunk, then a landscape page
        math = new_code_cell("wide_math()")
        expr = " + ".join(f"a_{{{k}}} x^{{{k}}}" for k in range(terms))
        math.outputs = [nbformat.v4.new_output("display_data", data={
            "text/latex": f"$\\displaystyle y = {expr}$", "text/plain": "y"})]
        nb.cells.append(math)
    tex_path = report_pdf.export_latex(nb, tmp_path, tmp_path / "latex", "today")
    pdf = report_pdf.run_xelatex(tex_path)
    log = tex_path.with_suffix(".log").read_text(encoding="utf-8", errors="replace")
    assert not re.search(r"Overfull \\hbox \((\d{2,}|[3-9])\.", log)  # nothing >= 3 pt too wide
    bbox = subprocess.run(["pdftotext", "-bbox", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    words = re.findall(r'<word xMin="([\d.]+)" yMin="([\d.]+)" xMax="([\d.]+)" '
                       r'yMax="([\d.]+)">([^<]*)</word>', bbox)
    numbers = [w for w in words if re.fullmatch(r"-?\d+\.\d+", w[4])]
    assert len(numbers) > 200 * 30 * 0.9
    # pdftotext's word boxes are one font size high (8 pt text: 7.97 pt, 7 pt text: 6.97 pt)
    heights = [float(w[3]) - float(w[1]) for w in numbers]
    assert min(heights) >= 7.9
    right = 595.28 - 22 / 25.4 * 72  # A4 width minus the right margin, in pt
    assert max(float(w[2]) for w in numbers) <= right + 1  # the tables' (portrait) pages
    tex = tex_path.read_text(encoding="utf-8")
    assert tex.count("\\QMfit{") == 2 and "max width=\\linewidth" not in tex.split("QMfit{")[-1]
    pages = subprocess.run(["pdfinfo", "-l", "100", str(pdf)], capture_output=True,
                           text=True).stdout
    assert re.search(r"rot:\s+90", pages)  # the widest equation on a landscape page


def test_html_folds_each_code_input_behind_a_closed_toggle(tmp_path):
    nb = _code_notebook()
    nb.cells.append(new_code_cell("   "))  # an empty input gets no toggle
    nb.cells.append(new_code_cell("second_input = 1"))
    chapter = report_chapters.chapter_of(tmp_path / "notebooks" / "03-three.ipynb")
    nav = {"index": "index.html", "pdf": None, "prev": None, "prev_title": None,
           "next": None, "next_title": None, "eq_prefix": "3."}
    text = report_html.export_html(nb, chapter, "Three", nav, "mathjax/MathJax.js")
    folds = re.findall(r'<details class="qm-code"><summary>code</summary>(.*?)</details>',
                       text, re.S)
    assert len(folds) == 2  # one per non-empty code input
    assert "hidden_input_marker" in folds[0] and "second_input" in folds[1]
    assert all("jp-InputArea" in f and "shown output" not in f for f in folds)  # outputs not
    assert "shown output 42" in text.split("</details>")[1]  # outputs visible, after the fold
    assert not re.search(r"<details[^>]*\sopen", text)  # closed by default
    srcs = re.findall(r'<script[^>]*\ssrc="([^"]+)"', text)
    assert srcs == ["mathjax/MathJax.js"]  # no script fetched for the toggle



def test_first_scorecard_notebook_starts_with_the_first_pair():
    # The scorecard is computed once into its disk cache by the first notebook asking for it;
    # one asking while that is still running computes it again (25 s of a core). So in the
    # report's start order (longest first, two at a time) the first notebook reading the cache
    # must be among the first two started, and the others start after it.
    notebooks = Path(__file__).resolve().parent.parent / "notebooks"
    paths = report_chapters.find_notebooks(notebooks)
    expected = report_execution.EXPECTED_SECONDS
    start = sorted(paths, key=lambda p: -expected.get(p.name, report_execution._UNKNOWN_SECONDS))
    readers = [p.name for p in start if "cached_scorecard(" in p.read_text(encoding="utf-8")]
    assert readers, "no notebook reads the cached scorecard"
    assert readers[0] in [p.name for p in start[:2]], (readers, [p.name for p in start])


def test_execution_errors_survive_the_worker_process_pickle():
    # parallel builds execute notebooks in worker processes: their errors come back pickled
    import pickle

    failed = report_execution.NotebookExecutionError(
        Path("nb/07-x.ipynb"), 2, 5, "x = 1 / 0\n", "Traceback ...\nZeroDivisionError: boom")
    again = pickle.loads(pickle.dumps(failed))
    assert type(again) is report_execution.NotebookExecutionError
    assert str(again) == str(failed) and "cell 3 of 5" in str(again)
    assert (again.notebook, again.cell_index, again.details) == (
        failed.notebook, failed.cell_index, failed.details)
    leftovers = report_execution.NotebookLeftoversError(Path("nb/08.ipynb"), ["cell 1, a path"])
    again = pickle.loads(pickle.dumps(leftovers))
    assert str(again) == str(leftovers) and again.leftovers == ["cell 1, a path"]
