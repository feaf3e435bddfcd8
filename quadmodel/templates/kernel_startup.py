# Run inside the kernel at start-up by the report build (IPKernelApp.exec_files), never imported.
#
# 1. The build sets MPLBACKEND=Agg in the kernel's environment; ipykernel then leaves that
#    backend alone and figures would never reach the notebook outputs.  Switch pyplot to the
#    inline backend so every figure is captured as image/png.
# 2. Give pandas DataFrames a text/latex repr (a booktabs tabular with LaTeX special characters
#    escaped: underscores in column names would otherwise stop xelatex).  The HTML repr is
#    untouched; the PDF picks text/latex, the HTML page text/html.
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
        # numbers right-aligned as in the text and HTML reprs, the rest (and the index) left
        align = "l" * cells.index.nlevels + "".join("r" if k in "iufc" else "l" for k in kinds)
        body = cells.to_latex(escape=True, index=True, column_format=align)
        note = f"\\\\[2pt]{{\\footnotesize {n_rows} rows $\\times$ {n_cols} columns}}\n" if truncated else ""
        return ("\\begin{center}\\adjustbox{max width=\\linewidth}{%\n" + body + "}" + note
                + "\\end{center}")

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
        body = styler.to_latex(hrules=True)
        if isinstance(caption, (tuple, list)):
            caption = caption[0]
        note = f"\\\\[2pt]{{\\footnotesize {_escape(caption)}}}\n" if caption else ""
        return ("\\begin{center}\\adjustbox{max width=\\linewidth}{%\n" + body + "}" + note
                + "\\end{center}")

    latex = ip.display_formatter.formatters["text/latex"]
    # by name, so pandas is only imported if a notebook uses it; pandas 3 reports the public
    # module ("pandas"), older versions the defining one
    for module in ("pandas", "pandas.core.frame"):
        latex.for_type_by_name(module, "DataFrame", _dataframe_latex)
    for module in ("pandas.io.formats.style", "pandas"):
        latex.for_type_by_name(module, "Styler", _styler_latex)


_quadmodel_report_setup()
del _quadmodel_report_setup
