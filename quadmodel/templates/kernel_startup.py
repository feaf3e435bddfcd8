# Run inside the kernel at start-up by the report build (IPKernelApp.exec_files), never imported.
#
# 1. The build sets MPLBACKEND=Agg in the kernel's environment; ipykernel then leaves that
#    backend alone and figures would never reach the notebook outputs.  Switch pyplot to the
#    inline backend so every figure is captured as image/png.
# 2. Give pandas DataFrames a text/latex repr (a booktabs longtable, never below 8 pt, wide
#    tables split into column groups, with LaTeX special characters escaped: underscores in
#    column names would otherwise stop xelatex).  The HTML repr is untouched; the PDF picks
#    text/latex, the HTML page text/html.
# 3. Display options that show whole tables and vectors (no "..." where values matter).
# Names are removed afterwards so notebooks start with a clean namespace.


def _quadmodel_report_setup():
    ip = get_ipython()  # noqa: F821 - defined in the kernel's namespace

    try:
        import matplotlib  # noqa: F401
    except ImportError:
        pass
    else:
        ip.run_line_magic("matplotlib", "inline")

    def _as_strings(df):
        """Cells as pandas prints them (same float formatting as the text and HTML reprs)."""
        try:
            from pandas.io.formats.format import format_array
        except ImportError:  # private helper moved: fall back to general format
            format_array = None
        out = df.copy().astype(object)
        for j in range(df.shape[1]):
            col = df.iloc[:, j]
            if format_array is not None and col.dtype.kind in "fc":
                values = [s.strip() for s in format_array(col._values, None)]
            elif col.dtype.kind in "fc":
                values = [f"{v:.6g}" for v in col]
            else:
                values = ["NaN" if v is None else str(v) for v in col]
            out.iloc[:, j] = values
        return out

    # The table rule of the PDF: text never below 8 pt (\footnotesize of the 10 pt book), no
    # scaling.  A table is a longtable (breaks across pages, header repeated) in \small when it
    # fits the line, else in \footnotesize; long text cells wrap in a paragraph column; a table
    # still wider than the line is split into column groups, each repeating the index.  Widths
    # are measured with the advance widths of the PDF's text font (DejaVu Serif, set in
    # quadmodel_book.tex.j2), read with matplotlib's FreeType wrapper; kerning is ignored (it
    # only narrows).  Without that font every character counts 0.66 em (DejaVu Serif's widest
    # common glyphs: digits 0.64 em; the minus 0.84 em is rare in pandas' output, which prints
    # a hyphen).  The text width is that of quadmodel_book.tex.j2 (A4, 22 mm margins).
    text_width_pt = (210 - 2 * 22) / 25.4 * 72.27
    sizes = (("small", 9.0), ("footnotesize", 8.0))
    # sep: 2 x \tabcolsep of 0.35 em (set in _longtable); wrap: widest paragraph column, and
    # the narrowest one a text column is wrapped to when the table is wider than the line;
    # slack: 1 % of the line for what the advance widths miss (rules, rounding)
    sep_em, wrap_em, min_wrap_em, slack = 0.7, 20.0, 8.0, 0.99
    fallback_em, unknown_em = 0.66, 1.0  # no font; a character the font lacks
    advance = {}  # character -> advance width in em, or None without the font

    def _font_advances():
        try:
            from matplotlib import font_manager, ft2font

            path = font_manager.findfont(font_manager.FontProperties(family="DejaVu Serif"),
                                         fallback_to_default=False)
            font = ft2font.FT2Font(path)
        except Exception:  # no matplotlib or no DejaVu Serif: the conservative estimate
            return None
        flags = getattr(getattr(ft2font, "LoadFlags", None), "NO_HINTING", None)
        if flags is None:  # matplotlib < 3.10
            flags = ft2font.LOAD_NO_HINTING
        font.set_size(1000, 72)  # 1000 pt at 72 dpi: advances in 1/1000 em, unhinted

        def em(ch):
            if not font.get_char_index(ord(ch)):
                return unknown_em
            return font.load_char(ord(ch), flags=flags).linearHoriAdvance / 65536 / 1000

        return em

    def _text_em(text):
        """Width of one line of text in em of its font size."""
        if "font" not in advance:
            advance["font"] = _font_advances()
        em = advance["font"]
        if em is None:
            return len(text) * fallback_em
        total = 0.0
        for ch in text:
            if ch not in advance:
                advance[ch] = em(ch)
            total += advance[ch]
        return total

    def _label_em(labels):
        return max((_text_em(" ".join(map(str, v)) if isinstance(v, tuple) else str(v))
                    for v in labels), default=0.0)

    def _column_ems(cells, kinds):
        """Width in em of each index level and each column, its paragraph width (None: no
        wrap) and the narrowest it may be wrapped to (8 em, its header or its longest word)."""
        index = [max(_label_em(cells.index.get_level_values(k)),
                     _text_em(str(cells.index.names[k] or ""))) + sep_em
                 for k in range(cells.index.nlevels)]
        cols, wraps, floors = [], [], []
        for j in range(cells.shape[1]):
            header = cells.columns[j]
            header = (max(map(_text_em, map(str, header))) if isinstance(header, tuple)
                      else _text_em(str(header)))
            body = max((_text_em(v) for v in cells.iloc[:, j]), default=0.0)
            text = kinds[j] not in "iufcb"
            width = max(header, min(body, wrap_em)) if text else max(header, body)
            cols.append(width + sep_em)
            wraps.append(width if width < body else None)
            if text and body > min_wrap_em:  # no narrower than its longest word
                word = max((_text_em(w) for v in cells.iloc[:, j] for w in v.split()),
                           default=0.0)
                floors.append(min(max(header, min_wrap_em, word), width) + sep_em)
            else:
                floors.append(width + sep_em)
        return index, cols, wraps, floors

    def _narrowed(index_em, cols, wraps, floors, line_em):
        """Text columns wrapped narrower, each in proportion to its slack above its floor,
        until the table fits the line or every one is at its floor."""
        over = sum(index_em) + sum(cols) - line_em
        room = sum(c - f for c, f in zip(cols, floors))
        if over <= 0 or room <= 0:
            return cols, wraps
        take = min(over, room) / room
        narrow = [c - (c - f) * take for c, f in zip(cols, floors)]
        wraps = [n - sep_em if n < c else w for n, c, w in zip(narrow, cols, wraps)]
        return narrow, wraps

    def _column_groups(index_em, col_em, line_em):
        groups, current, used = [], [], sum(index_em)
        for j, w in enumerate(col_em):
            if current and used + w > line_em:
                groups.append(current)
                current, used = [], sum(index_em)
            current.append(j)
            used += w
        return groups + [current] if current else groups

    def _longtable(cells, kinds, wraps, size, note):
        align = "l" * cells.index.nlevels + "".join(
            f">{{\\raggedright\\arraybackslash}}p{{{w:.1f}em}}" if w is not None
            else ("r" if k in "iufc" else "l") for k, w in zip(kinds, wraps))
        body = cells.to_latex(escape=True, index=True, column_format=align, longtable=True)
        return (f"\\begingroup\\{size}\\setlength{{\\tabcolsep}}{{0.35em}}%\n" + body
                + (f"\\nopagebreak\\par\\centering{{\\footnotesize {note}}}\\par\n" if note else "")
                + "\\endgroup\n")

    def _dataframe_latex(df):
        import pandas as pd

        n_rows, n_cols = df.shape
        max_rows = pd.get_option("display.max_rows") or n_rows
        min_rows = pd.get_option("display.min_rows") or max_rows
        max_cols = pd.get_option("display.max_columns") or n_cols
        cells = _as_strings(df)
        kinds = [df.iloc[:, j].dtype.kind for j in range(n_cols)]
        truncated = False
        if n_cols > max_cols:
            half = max(max_cols // 2, 1)
            dots = pd.DataFrame({"...": ["..."] * n_rows}, index=cells.index)
            cells = pd.concat([cells.iloc[:, :half], dots, cells.iloc[:, -half:]], axis=1)
            kinds = kinds[:half] + ["O"] + kinds[-half:]
            truncated = True
        if n_rows > max_rows:
            half = max(min(min_rows, max_rows) // 2, 1)
            dots = pd.DataFrame([["..."] * cells.shape[1]], columns=cells.columns, index=["..."])
            head, tail = cells.iloc[:half], cells.iloc[-half:]
            if head.index.nlevels == 1:
                cells = pd.concat([head, dots, tail])
            else:
                cells = pd.concat([head, tail])
            truncated = True
        shape = f"{n_rows} rows $\\times$ {n_cols} columns" if truncated else ""
        index_em, natural, natural_wraps, floors = _column_ems(cells, kinds)
        for size, pt in sizes:
            line_em = slack * text_width_pt / pt
            col_em, wraps = _narrowed(index_em, natural, natural_wraps, floors, line_em)
            if sum(index_em) + sum(col_em) <= line_em:
                return _longtable(cells, kinds, wraps, size, shape)
        # \footnotesize, the last size: groups of columns at their narrowest, then each
        # group's text columns as wide as its line allows
        groups = _column_groups(index_em, col_em, line_em)
        parts = []
        for g in groups:
            what = (f"columns {g[0] + 1}" + (f"--{g[-1] + 1}" if len(g) > 1 else "")
                    + f" of {cells.shape[1]}")
            _, wraps = _narrowed(index_em, [natural[j] for j in g],
                                 [natural_wraps[j] for j in g], [floors[j] for j in g], line_em)
            parts.append(_longtable(cells.iloc[:, g], [kinds[j] for j in g], wraps, size,
                                    what + (f"; {shape}" if shape else "")))
        return "\n".join(parts)

    def _escape(text):
        specials = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                    "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                    "^": r"\textasciicircum{}"}
        return "".join(specials.get(ch, ch) for ch in str(text))

    def _styler_latex(styler):
        # A Styler keeps the author's cell formatting; its index labels, index names and caption
        # are escaped here (string cells formatted by the author are not: use escape="latex").
        import copy

        styler = copy.deepcopy(styler)
        caption = styler.caption
        styler.caption = None  # a caption would make a floating table environment
        for axis in (0, 1):
            styler.format_index(escape="latex", axis=axis)
            if hasattr(styler, "format_index_names"):  # pandas >= 3.0
                styler.format_index_names(escape="latex", axis=axis)
        # the table rule above, in \\footnotesize (a Styler's own formatting is not measured)
        body = styler.to_latex(hrules=True, environment="longtable")
        if isinstance(caption, (tuple, list)):
            caption = caption[0]
        note = (f"\\nopagebreak\\par\\centering{{\\footnotesize {_escape(caption)}}}\\par\n"
                if caption else "")
        return ("\\begingroup\\footnotesize\\setlength{\\tabcolsep}{0.35em}%\n" + body + note
                + "\\endgroup\n")

    # Show whole tables and vectors, not "..." where the values matter: every column and up
    # to 250 rows of a DataFrame (the PDF splits wide tables into column groups, the HTML
    # scrolls), full cell texts, and numpy arrays up to 10000 elements.
    try:
        import numpy as np
    except ImportError:
        pass
    else:
        # numpy keeps its print options per context (contextvars) and each cell runs in its
        # own: set them at the start of every cell, unless the notebook changed the threshold.
        default = np.get_printoptions()["threshold"]

        def _whole_arrays(*_):
            if np.get_printoptions()["threshold"] == default:
                np.set_printoptions(threshold=10_000)

        ip.events.register("pre_run_cell", _whole_arrays)
    try:
        import pandas as pd
    except ImportError:
        pass
    else:
        pd.set_option("display.max_columns", None)
        pd.set_option("display.max_colwidth", None)
        pd.set_option("display.max_rows", 250)
        pd.set_option("display.min_rows", 20)  # shown of a longer one

    latex = ip.display_formatter.formatters["text/latex"]
    # by name, so pandas is only imported if a notebook uses it; pandas 3 reports the public
    # module ("pandas"), older versions the defining one
    for module in ("pandas", "pandas.core.frame"):
        latex.for_type_by_name(module, "DataFrame", _dataframe_latex)
    for module in ("pandas.io.formats.style", "pandas"):
        latex.for_type_by_name(module, "Styler", _styler_latex)


_quadmodel_report_setup()
del _quadmodel_report_setup
