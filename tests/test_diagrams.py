"""The block diagrams of the report (quadmodel.diagrams): each figure carries the report's
blocks and signals, follows the model's sizes and gains, and renders to PNG offline."""

import inspect

import matplotlib
import matplotlib.pyplot
import pytest

from quadmodel import diagrams
from quadmodel.model.parameters import Parameters

#: The blocks and signals each figure of the report shows (from its caption and text);
#: a drawing that drops one of them fails.
REQUIRED = {
    "3.1": ["Internal controller", "Aerodynamics", "Forces and torques", "Rigid body",
            r"S_\omega", "S_{col}", r"\Omega", "F_{rot}", r"\tau_{drag}", "F_{tot}",
            r"\tau_{tot}", r"P,\ \Theta", "continuous"],
    "3.2": ["system identification", "Thrust polynomial", "eq. 3.26", "eq. 3.27",
            r"{}^b\omega", "{}^bF_{tot}", "Rigid body", r"H_{\phi}(s)", r"H_{\psi}(s)",
            "continuous"],
    "3.3": ["RC transmitter", "Receiver", "Attitude controller", "Motor controllers",
            "Motors", "gyroscopes", r"\Omega_1"],
    "10.1": ["Position control", "Attitude/velocity control", "Yaw control",
             r"C_z(\psi)", "K = 0.2", r"0.2 + \dfrac{0.03}{s}", r"0.45 + \dfrac{0.15}{s}",
             r"50 + \dfrac{5}{s}", "k_{v_z} = 30", "= 200", r"S_\psi", "S_{col}",
             "x_{ref}", r"\psi_{ref}", "discrete time, T = 0.01 s"],
    "10.2": ["Conlink", "6 inputs, 4 used", "Vicon", "State vector", "12 elements",
             "Position control", "Yaw control", "X-3D-BL", "100 Hz"],
    "10.4": ["K_p", "K_i", "K_d", "Discrete-time integrator", "auto", "e(k)", "u(k)"],
    "11.1": [r"\Gamma", r"\Phi", "z^{-1}", "H", "-K", "u(k)", "y(k)", r"\mathbb{R}^{15}"],
    "11.2": [r"\hat{x}(k)", r"\hat{y}", "L", "observer", "15x6"],
    "11.4": ["K_s", r"\hat{x}(k)", "observer", "L: 15x6", "K_s: 4x15"],
    "11.5": ["K_r", "H_r", "x_r", "r(k)", "step model", "K_r: 4x4", "x(k)"],
    "11.6": ["K_r", "H_r", "K_s", "L", "observer"],
    "11.7": ["K_i", "x_i", "T z^{-1}/(1 - z^{-1})", "K_r", "K_s", "L", "K_i: 4x4"],
    "11.8": [r"C_z(\psi)", "K_s[:, x, y]", r"K_s[:, \mathrm{rest}]", "other 13 states",
             "states 1, 2"],
    "11.9": ["LQ controller", r"\pm 100", r"F_z \to S_{col}", "S_{col}", r"S_{\psi}",
             "numbered ellipses", "10", r"\psi"],
    "13.1": ["eq. 13.1-13.12", "(1, 0.01) intended", "(0, 1) printed", "K_i", "K_r",
             "K_s", "L", r"x_i(k+1) = a x_i + g e"],
}


def text(number, **kw):
    """The figure's labels joined, a line break read as a space ("Internal\\ncontroller")."""
    return " | ".join(diagrams.labels(diagrams.FIGURES[number](**kw))).replace("\n", " ")


def test_one_function_per_figure_claimed():
    names = {n: f.__name__ for n, f in diagrams.FIGURES.items()}
    assert set(names) == set(REQUIRED)
    for number, name in names.items():
        assert name.startswith("fig_" + number.replace(".", "_") + "_"), (number, name)
        assert f"Fig. {number}" in inspect.getdoc(diagrams.FIGURES[number])
        assert name in diagrams.__all__
    drawn = {n for n in diagrams.__all__ if n.startswith("fig_")}
    assert drawn == set(names.values())


@pytest.mark.parametrize("number", sorted(REQUIRED))
def test_diagram_shows_the_reports_blocks(number):
    shown = text(number)
    missing = [r for r in REQUIRED[number] if r not in shown]
    assert not missing, f"Fig. {number} lacks {missing}"


@pytest.mark.parametrize("number", sorted(REQUIRED))
def test_diagram_renders_to_png(number, tmp_path):
    fig = diagrams.matplotlib_figure(diagrams.diagram(number))
    assert isinstance(fig, matplotlib.figure.Figure)
    w, h = fig.get_size_inches()
    assert 1.0 < w <= 8.0 and 0.5 < h < 8.0          # fits the A4 text width
    path = tmp_path / f"fig-{number.replace('.', '-')}.png"
    fig.savefig(path)
    matplotlib.pyplot.close(fig)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_diagrams_follow_the_parameters():
    p = Parameters().replace(pid_kp_x=0.3, pid_K=0.25, T=0.02, pid_cutoff_hz=20.0)
    cascade = text("10.1", params=p)
    assert r"0.3 + \dfrac{0.03}{s}" in cascade and "K = 0.25" in cascade
    assert "T = 0.02 s" in cascade and "T = 0.01 s" not in cascade
    assert "(1, 0.02) intended" in text("13.1", params=p)
    assert "50 Hz" in text("10.2", params=p)


def test_bad_input_is_refused_clearly():
    with pytest.raises(diagrams.DiagramError, match="Parameters"):
        diagrams.fig_11_7_integral_action({"T": 0.01})
    with pytest.raises(diagrams.DiagramError, match="no diagram of Fig. '11.3'"):
        diagrams.diagram("11.3")
    with pytest.raises(diagrams.DiagramError, match="schemdraw Drawing"):
        diagrams.matplotlib_figure(None)


def test_every_label_is_balanced_mathtext():
    for number in REQUIRED:
        for label in diagrams.labels(diagrams.diagram(number)):
            assert label.count("$") % 2 == 0, (number, label)
            assert "$$" not in label, (number, label)


def _layout(number):
    """The rendered texts and box outlines of a figure, in display coordinates."""
    import schemdraw.flow as flow
    from matplotlib.transforms import Bbox

    d = diagrams.diagram(number)
    fig = diagrams.matplotlib_figure(d)
    fig.canvas.draw()
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    texts = [(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts
             if t.get_text().strip()]
    boxes = []
    for e in d.elements:
        drawn = e._userparams.get("lw", 1) != 0 and "ls" not in e._userparams  # no frames
        if isinstance(e, flow.Box) and drawn:
            b = e.get_bbox(transform=True)
            boxes.append(Bbox(ax.transData.transform([(b.xmin, b.ymin), (b.xmax, b.ymax)])))
    return fig, texts, boxes


@pytest.mark.parametrize("number", sorted(REQUIRED))
def test_no_text_overlaps_text_or_runs_past_a_box(number):
    """What a reader sees: no two labels on top of each other, no label half in a box
    (a box's own text lies wholly inside it), nothing cut off at the figure's edge."""
    fig, texts, boxes = _layout(number)
    shrink = 1.5                                   # pixels of antialiasing slack
    tight = [(s, b.padded(-shrink)) for s, b in texts]
    clashes = [(a, b) for i, (a, ba) in enumerate(tight) for b, bb in tight[i + 1:]
               if ba.overlaps(bb)]
    assert not clashes, f"Fig. {number}: labels overlap: {clashes}"
    for s, b in tight:
        for box in boxes:
            inside = (box.x0 <= b.x0 and b.x1 <= box.x1 and box.y0 <= b.y0 and b.y1 <= box.y1)
            assert inside or not box.overlaps(b), f"Fig. {number}: {s!r} runs past a box"
    W, H = fig.get_size_inches() * fig.dpi
    matplotlib.pyplot.close(fig)
    for s, b in tight:
        assert 0 <= b.x0 and b.x1 <= W and 0 <= b.y0 and b.y1 <= H, \
            f"Fig. {number}: {s!r} is cut off at the figure's edge"


@pytest.mark.slow
@pytest.mark.parametrize("number", sorted(REQUIRED))
def test_printed_at_least_8pt_on_the_a4_text_width(number):
    """The PDF scales a figure down to the text width (6.5 in): 9 pt text stays >= 8 pt."""
    fig = diagrams.matplotlib_figure(diagrams.diagram(number))
    w, _ = fig.get_size_inches()
    matplotlib.pyplot.close(fig)
    assert diagrams.FONTSIZE * min(1.0, 6.5 / w) >= 8.0, f"Fig. {number}: {w:.2f} in wide"


@pytest.mark.slow
@pytest.mark.parametrize("number", ["11.5", "11.6", "11.7", "13.1"])
def test_step_model_feeds_the_identity_back_over_its_delay(number):
    """x_r(k+1) = I x_r(k) (eq. 11.48): the I is a box of its own, drawn inside the step
    model's frame and on no other label."""
    fig, texts, boxes = _layout(number)
    matplotlib.pyplot.close(fig)
    ident = [b for s, b in texts if s == "I"]
    assert len(ident) == 1, f"Fig. {number}: the identity I is not drawn"
    (b,) = ident
    assert any(box.x0 <= b.x0 and b.x1 <= box.x1 and box.y0 <= b.y0 and b.y1 <= box.y1
               for box in boxes), f"Fig. {number}: I is not in a box"
    frame = [t for s, t in texts if s.startswith("step model")]
    assert frame and not any(b.overlaps(t) for s, t in texts if s != "I")
