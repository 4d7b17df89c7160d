"""A small self-contained HTML report: headings, text, tables (pandas) and figures
embedded as base64 PNG, so the file opens offline in any browser."""
from __future__ import annotations

import base64
import html
import io
from pathlib import Path


class HtmlReport:
    """Collect sections and write one HTML file (figures also saved as PNG beside it).

    Examples
    --------
    >>> r = HtmlReport("Title")
    >>> r.text("Hello")
    >>> "Hello" in r.render()
    True
    """

    def __init__(self, title: str):
        self.title = title
        self.parts: list[str] = []
        self.figures: list[tuple[str, bytes]] = []

    def heading(self, text: str, level: int = 2) -> None:
        self.parts.append(f"<h{level}>{html.escape(text)}</h{level}>")

    def text(self, text: str) -> None:
        """A paragraph of plain text; ``**words**`` are set in bold."""
        body = html.escape(text)
        parts = body.split("**")
        body = "".join(f"<b>{p}</b>" if i % 2 else p for i, p in enumerate(parts)) if len(parts) % 2 else body
        self.parts.append(f"<p>{body}</p>")

    def table(self, df, caption: str = "", float_format: str | None = None, formats: dict | None = None) -> None:
        """Add a pandas DataFrame as an HTML table. Numbers are formatted per column from the
        unit in its name (:func:`ems.report.style.column_format`; ``formats`` maps a column to
        a format, ``float_format`` sets one for every other column); NaN shows as a dash.
        Wide tables scroll within the page."""
        import numpy as np

        from .style import column_format, format_value

        formats = dict(formats or {})
        columns, numeric = [], []
        for c in df.columns:
            col = df[c]
            if col.dtype.kind in "fiu":
                fmt = formats.get(c) or float_format or column_format(c)
                if col.dtype.kind in "iu" and c not in formats and float_format is None:
                    fmt = "{:.0f}"
                vals = col.to_numpy(dtype=float)
                finite = vals[np.isfinite(vals)]
                scale = float(np.max(np.abs(finite))) if finite.size else 1.0
                columns.append([format_value(float(x), fmt, scale) for x in vals])
                numeric.append(True)
            else:
                columns.append([format_value(x, "") for x in col])
                numeric.append(col.dtype == bool)
        esc = html.escape
        head = "".join(f"<th class='{'n' if n else 's'}'>{esc(str(c))}</th>" for c, n in zip(df.columns, numeric))
        rows = "".join("<tr>" + "".join(f"<td class='{'n' if n else 's'}'>{esc(col[i])}</td>"
                                        for col, n in zip(columns, numeric)) + "</tr>" for i in range(len(df)))
        cap = f"<caption>{esc(caption)}</caption>" if caption else ""
        self.parts.append(f"<div class='scroll'><table class='t'>{cap}<thead><tr>{head}</tr></thead>"
                          f"<tbody>{rows}</tbody></table></div>")

    def figure(self, fig, name: str, caption: str = "") -> None:
        """Embed a matplotlib figure (and keep its PNG bytes to write beside the report)."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        data = buf.getvalue()
        self.figures.append((name, data))
        b64 = base64.b64encode(data).decode()
        self.parts.append(f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,{b64}'/>"
                          f"<figcaption>{html.escape(caption)}</figcaption></figure>")

    def render(self) -> str:
        style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
                 "table.t{border-collapse:collapse;margin:1em 0;font-size:90%}"
                 "table.t td,table.t th{border-bottom:1px solid #ccc;padding:3px 8px}"
                 "table.t .n{text-align:right}table.t .s{text-align:left}"
                 "table.t th{vertical-align:bottom}div.scroll{overflow-x:auto;max-width:100%}"
                 "caption{font-weight:bold;text-align:left}figure{margin:1em 0}figure img{max-width:100%}"
                 "figcaption{color:#555;font-size:90%}p.note{color:#555;font-size:90%}")
        return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(self.title)}</title>"
                f"<style>{style}</style></head><body><h1>{html.escape(self.title)}</h1>" + "\n".join(self.parts)
                + "</body></html>")

    def write(self, directory) -> Path:
        """Write ``report.html`` and the figures as PNG files into ``directory``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        for name, data in self.figures:
            (d / f"{name}.png").write_bytes(data)
        path = d / "report.html"
        path.write_text(self.render())
        return path
