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
        truncated = False
        if n_cols > max_cols:
            half = max(max_cols // 2, 1)
            dots = pd.DataFrame({"...": ["..."] * n_rows}, index=cells.index)
            cells = pd.concat([cells.iloc[:, :half], dots, cells.iloc[:, -half:]], axis=1)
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
        body = cells.to_latex(escape=True, index=True)
        note = f"\n\n{{\\footnotesize {n_rows} rows $\\times$ {n_cols} columns}}" if truncated else ""
        return "\\begin{center}\\adjustbox{max width=\\linewidth}{%\n" + body + "}\\end{center}" + note

    def _styler_latex(styler):
        import copy

        styler = copy.deepcopy(styler)
        styler.format_index(escape="latex", axis=0)
        styler.format_index(escape="latex", axis=1)
        body = styler.to_latex(hrules=True)
        return "\\begin{center}\\adjustbox{max width=\\linewidth}{%\n" + body + "}\\end{center}"

    latex = ip.display_formatter.formatters["text/latex"]
    latex.for_type_by_name("pandas.core.frame", "DataFrame", _dataframe_latex)
    latex.for_type_by_name("pandas.io.formats.style", "Styler", _styler_latex)


_quadmodel_report_setup()
del _quadmodel_report_setup
