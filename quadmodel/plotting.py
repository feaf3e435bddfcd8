"""One figure style for the workbook; every figure is saved under ``figures/`` named by the
report figure it reproduces (``fig-8-8-bode-collective-z.png``)."""

from __future__ import annotations

import base64
import html
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import control as ct
import matplotlib as mpl
import matplotlib.pyplot as plt
import numpy as np

from quadmodel.memo import memo
from quadmodel.errors import QuadmodelError
from quadmodel.files import save_figure
from quadmodel.model import linear

__all__ = ["FIGURES", "ORIGINAL_FIGURES", "STYLE", "FigureError", "FigureNumberError", "Figure", "use_style",
           "figure_path", "save", "figure", "check_figure_number", "original_figure_count",
           "latex_escape", "figure_label", "figure_html", "figure_metadata", "bode"]

FIGURES = Path(__file__).resolve().parent.parent / "figures"
#: How many figures each chapter of the original has (numbers the build's new figures).
ORIGINAL_FIGURES = Path(__file__).resolve().parent.parent / "data" / "original_figures.toml"

STYLE = {
    "figure.figsize": (7.0, 4.2),          # fits an A4 text width at 100 % in the PDF
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "savefig.bbox": "tight",
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "lines.linewidth": 1.6,
    "legend.fontsize": 9,
    "legend.framealpha": 0.85,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


def use_style() -> None:
    """Apply the workbook style to matplotlib's global settings."""
    mpl.rcParams.update(STYLE)


def figure_path(name: str, folder: Path | str | None = None) -> Path:
    """``figures/<name>.png``; `name` must be a slug such as ``fig-8-1-step-responses``."""
    if not re.fullmatch(r"[a-z0-9][a-z0-9.-]*", name):
        raise ValueError(f"figure name {name!r} must be lower-case letters, digits, '-', '.'")
    folder = Path(folder) if folder else FIGURES
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{name}.png"


def save(fig: plt.Figure, name: str, folder: Path | str | None = None) -> Path:
    """Save `fig` as ``figures/<name>.png`` and return the path; the file is replaced whole
    or not at all (`quadmodel.files.save_figure`). The bounding box is tight and the
    resolution `STYLE`'s whatever the global style, so labels outside the axes are never cut
    off in a notebook that did not call `use_style`."""
    return save_figure(fig, figure_path(name, folder), dpi=STYLE["savefig.dpi"],
                       bbox_inches="tight")


class FigureError(QuadmodelError):
    """A figure that cannot be shown with a caption (no caption, a number in the caption)."""


class FigureNumberError(FigureError):
    """A figure number that is not one of the original report's ("8.x", "8.12" in a chapter
    of 8 figures)."""


_NUMBER = re.compile(r"(?P<chapter>[1-9][0-9]?|[A-Z])\.(?P<index>[1-9][0-9]*)")


@memo(1)
def _original_counts() -> dict[str, int]:
    with open(ORIGINAL_FIGURES, "rb") as f:
        return {str(k): int(v) for k, v in tomllib.load(f)["chapters"].items()}


def original_figure_count(chapter: str) -> int:
    """How many figures chapter `chapter` ("8", "A") of the original has (0 if none), from
    ``data/original_figures.toml`` (counted from the reference text's captions)."""
    return _original_counts().get(str(chapter), 0)


def check_figure_number(number: str) -> tuple[str, int]:
    """``(chapter, index)`` of an original figure number such as "8.8" or "A.23".

    Raises `FigureNumberError` for a malformed number or one the original does not have."""
    m = _NUMBER.fullmatch(number) if isinstance(number, str) else None
    if m is None:
        raise FigureNumberError(
            f"figure number {number!r} is not a figure of the original report: give it as "
            "'<chapter>.<index>' with the report's numbers (\"8.8\", \"A.23\"), or "
            "number=None for a figure the original does not have")
    chapter, index = m["chapter"], int(m["index"])
    count = original_figure_count(chapter)
    if index > count:
        have = f"figures {chapter}.1-{chapter}.{count}" if count else "no figures"
        raise FigureNumberError(
            f"figure number {number!r}: chapter {chapter} of the original has {have} "
            f"({ORIGINAL_FIGURES.name}); use number=None for a new figure")
    return chapter, index


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                  "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    """`text` as LaTeX text: the ten special characters escaped, Unicode (Greek, °, →) kept
    as it is (the book's DejaVu fonts have the glyphs). Captions are plain text, not maths."""
    return "".join(_LATEX_SPECIAL.get(c, c) for c in text)


def figure_label(number: str | None, new: bool) -> str:
    """The caption's label: "Figure 8.8", "Figure 8.9 (new)", "Figure (new)" (not yet
    numbered: a new figure shown interactively, numbered by the report build)."""
    head = f"Figure {number}" if number else "Figure"
    return f"{head} (new)" if new else head


def figure_html(png: bytes, caption: str, number: str | None, new: bool) -> str:
    """The figure as an HTML ``<figure>``: the PNG inline and a ``<figcaption>``
    "Figure 8.8: caption" (new figures: "Figure 8.9 (<em>new</em>): caption")."""
    label = f"<b>{figure_label(number, new=False)}</b>" + (" (<em>new</em>)" if new else "")
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure class="qm-figure" style="margin:1em 0;text-align:center">'
            f'<img src="data:image/png;base64,{data}" alt="{html.escape(caption)}" '
            f'style="max-width:100%"/>'
            f'<figcaption style="font-size:90%;margin-top:0.3em">{label}: '
            f'{html.escape(caption)}</figcaption></figure>')


def figure_metadata(name: str, caption: str, number: str | None, new: bool) -> dict:
    """What the report build reads from a figure's output (``metadata["quadmodel"]
    ["figure"]``): the build numbers new figures there and both HTML and PDF follow it."""
    return {"name": name, "caption": caption, "caption_latex": latex_escape(caption),
            "number": number, "new": new}


@dataclass(frozen=True)
class Figure:
    """A saved figure with its caption, displayed (last expression of a cell) as the image
    and "Figure 8.8: caption"; `number` is the original's figure it reproduces, ``None``
    for a new one."""

    path: Path
    name: str
    caption: str
    number: str | None = None

    @property
    def new(self) -> bool:
        return self.number is None

    def __str__(self) -> str:
        return f"{figure_label(self.number, self.new)}: {self.caption}"

    def _repr_mimebundle_(self, include=None, exclude=None):
        png = self.path.read_bytes()
        data = {"image/png": base64.b64encode(png).decode("ascii"),
                "text/html": figure_html(png, self.caption, self.number, self.new),
                "text/plain": str(self)}
        meta = {"quadmodel": {"figure": figure_metadata(self.name, self.caption, self.number,
                                                        self.new)}}
        return data, meta


def figure(fig: plt.Figure, name: str, caption: str, *, number: str | None = None,
           folder: Path | str | None = None) -> Figure:
    """Save `fig` as ``figures/<name>.png`` (`save`), close it, and return its `Figure`:
    put the call last in a cell and the image is shown once, with its caption.

    `number` is the original report's figure it reproduces ("8.8", "A.23"); ``None`` marks a
    figure the original does not have, which the report build numbers after the chapter's
    original figures (8.9, 8.10, ...) and marks *new*. `caption` is one plain-text sentence
    without a "Fig. x.y" prefix. A malformed or unknown `number` raises `FigureNumberError`
    before anything is saved."""
    if number is not None:
        check_figure_number(number)
    if not isinstance(caption, str) or not caption.strip():
        raise FigureError(f"figure {name!r} needs a caption: one sentence saying what "
                                "is shown")
    if re.match(r"\s*fig(ure|\.)?\s*[0-9A-Z]+\.\d", caption, re.IGNORECASE):
        raise FigureError(f"caption {caption!r} starts with a figure number: drop it, "
                                "the number comes from `number=`")
    path = save(fig, name, folder)
    plt.close(fig)
    return Figure(path=path, name=name, caption=caption.strip(), number=number)


def bode(systems: dict[str, ct.LTI], omega: np.ndarray, title: str, *,
         hz: bool = False, fig: plt.Figure | None = None) -> plt.Figure:
    """Magnitude [dB] and unwrapped phase [deg] of SISO systems on one figure.

    Uses `quadmodel.model.linear.frequency_response` (unit circle for discrete systems) so
    continuous and sampled models can share the axes; `hz` labels the axis in Hz.
    """
    fig = fig or plt.figure(figsize=(7.0, 5.2))
    ax_mag, ax_ph = fig.subplots(2, 1, sharex=True)
    x = omega / (2 * np.pi) if hz else omega
    for label, sys in systems.items():
        H = linear.frequency_response(sys, omega)
        ax_mag.semilogx(x, 20 * np.log10(np.abs(H)), label=label)
        ax_ph.semilogx(x, np.degrees(np.unwrap(np.angle(H))), label=label)
    ax_mag.set_ylabel("magnitude [dB]")
    ax_ph.set_ylabel("phase [deg]")
    ax_ph.set_xlabel("frequency [Hz]" if hz else "frequency [rad/s]")
    ax_mag.set_title(title)
    ax_mag.legend(loc="best")
    return fig
