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
        self.parts.append(f"<p>{html.escape(text)}</p>")

    def table(self, df, caption: str = "", float_format: str = "{:.3g}") -> None:
        """Add a pandas DataFrame as an HTML table."""
        cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
        body = df.to_html(index=False, float_format=lambda x: float_format.format(x), border=0, classes="t")
        self.parts.append(body.replace("<table", f"<table data-caption='{html.escape(caption)}'", 1).replace(
            "<thead>", f"{cap}<thead>", 1))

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
                 "table.t td,table.t th{border-bottom:1px solid #ccc;padding:3px 8px;text-align:right}"
                 "caption{font-weight:bold;text-align:left}figure img{max-width:100%}")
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
