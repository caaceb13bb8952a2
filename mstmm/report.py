"""Self-contained HTML reports: one file, plots embedded as PNG data URIs.

Shared by ``crosscheck``, ``scenarios`` and ``miner`` (written once, as the design asks),
so it depends only on the standard library and, for figures, matplotlib.

Examples
--------
>>> rep = Report("Cross-check of the UFCMT model")
>>> sec = rep.section("Natural frequencies")
>>> sec.table(["mode", "f [Hz]"], [[1, 36.5], [2, 41.0]], caption="MSTMM")
>>> rep.write("out/report.html")                                    # doctest: +SKIP
"""

from __future__ import annotations

import base64
import html
import io
import math
import platform
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Sequence

__all__ = ["Report", "Section", "format_cell"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;
     max-width:1100px;margin:2em auto;padding:0 1em;color:#1b1b1b;line-height:1.45}
h1{border-bottom:2px solid #333;padding-bottom:.2em}
h2{margin-top:2em;border-bottom:1px solid #bbb}
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}
caption{caption-side:top;text-align:left;font-weight:600;padding:.3em 0}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f0f0f0}
td.text,th.text{text-align:left}
tr.fail td{background:#fde2e2}
tr.pass td.verdict{color:#176b2c;font-weight:600}
tr.fail td.verdict{color:#a11;font-weight:700}
figure{margin:1em 0}
figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#444}
.meta{font-size:.85em;color:#555}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto}
"""


def format_cell(value: Any, digits: int = 4) -> str:
    """Text of one table cell: floats to ``digits`` significant digits, None as a dash."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value != 0 and (abs(value) >= 1e6 or abs(value) < 1e-3):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}g}"
    return str(value)


def _png_data_uri(fig_or_png: Any, dpi: int = 110) -> str:
    """A matplotlib figure, PNG bytes or a PNG file as a ``data:image/png`` URI."""
    if isinstance(fig_or_png, (bytes, bytearray)):
        data = bytes(fig_or_png)
    elif isinstance(fig_or_png, (str, Path)):
        data = Path(fig_or_png).read_bytes()
    else:                                            # a matplotlib Figure
        buf = io.BytesIO()
        fig_or_png.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
        data = buf.getvalue()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("report figure: not PNG data")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


@dataclass
class Section:
    """A titled part of a report; add text, tables and figures in order."""

    title: str
    _parts: list[str] = field(default_factory=list)

    def text(self, text: str) -> "Section":
        """A paragraph (plain text, escaped)."""
        self._parts.append(f"<p>{html.escape(text)}</p>")
        return self

    def pre(self, text: str) -> "Section":
        """Preformatted text (commands, settings)."""
        self._parts.append(f"<pre>{html.escape(text)}</pre>")
        return self

    def table(self, columns: Sequence[str], rows: Iterable[Sequence[Any]], *,
              caption: str | None = None, passed: Sequence[bool | None] | None = None,
              digits: int = 4) -> "Section":
        """A table; ``passed`` (one per row) colours failing rows and marks verdicts."""
        rows = [list(r) for r in rows]
        out = ["<table>"]
        if caption:
            out.append(f"<caption>{html.escape(caption)}</caption>")
        out.append("<thead><tr>" + "".join(
            f"<th>{html.escape(str(c))}</th>" for c in columns) + "</tr></thead><tbody>")
        for i, row in enumerate(rows):
            if len(row) != len(columns):
                raise ValueError(f"report table {caption or self.title!r}: row {i} has "
                                 f"{len(row)} cells, expected {len(columns)}")
            verdict = None if passed is None else passed[i]
            cls = "" if verdict is None else (' class="pass"' if verdict else ' class="fail"')
            cells = []
            for c in row:
                txt = html.escape(format_cell(c, digits))
                kind = "text" if isinstance(c, str) else ""
                if isinstance(c, bool):
                    kind = "verdict"
                cells.append(f'<td class="{kind}">{txt}</td>' if kind else f"<td>{txt}</td>")
            out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
        out.append("</tbody></table>")
        self._parts.append("".join(out))
        return self

    def figure(self, fig_or_png: Any, caption: str = "", *, dpi: int = 110,
               alt: str | None = None) -> "Section":
        """An embedded PNG: a matplotlib Figure (closed afterwards), PNG bytes or a file."""
        uri = _png_data_uri(fig_or_png, dpi)
        if hasattr(fig_or_png, "savefig"):
            try:
                import matplotlib.pyplot as plt
                plt.close(fig_or_png)
            except Exception:                      # pragma: no cover - closing is cosmetic
                pass
        alt = html.escape(alt or caption or self.title)
        cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
        self._parts.append(f'<figure><img alt="{alt}" src="{uri}">{cap}</figure>')
        return self

    def html(self) -> str:
        return f"<section><h2>{html.escape(self.title)}</h2>{''.join(self._parts)}</section>"


class Report:
    """An HTML report made of sections; :meth:`write` gives one self-contained file."""

    def __init__(self, title: str, *, subtitle: str | None = None):
        self.title = title
        self.subtitle = subtitle
        self.sections: list[Section] = []
        self.settings: dict[str, Any] = {}

    def section(self, title: str) -> Section:
        sec = Section(title)
        self.sections.append(sec)
        return sec

    def setting(self, name: str, value: Any) -> None:
        """A run setting or engine version, listed at the end of the report."""
        self.settings[name] = value

    def html(self) -> str:
        try:
            from importlib.metadata import version
            pkg = version("ufcmt-twin")
        except Exception:                          # pragma: no cover - not installed
            pkg = "unknown"
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        meta = (f"ufcmt-twin {html.escape(pkg)} · Python {platform.python_version()} · "
                f"{html.escape(platform.platform())} · generated {stamp}")
        body = [f"<h1>{html.escape(self.title)}</h1>"]
        if self.subtitle:
            body.append(f"<p>{html.escape(self.subtitle)}</p>")
        body.append(f'<p class="meta">{meta}</p>')
        body.extend(s.html() for s in self.sections)
        if self.settings:
            rows = "".join(f'<tr><td class="text">{html.escape(str(k))}</td>'
                           f'<td class="text">{html.escape(format_cell(v))}</td></tr>'
                           for k, v in self.settings.items())
            body.append("<section><h2>Settings and versions</h2><table><thead><tr>"
                        "<th class=\"text\">setting</th><th class=\"text\">value</th></tr>"
                        f"</thead><tbody>{rows}</tbody></table></section>")
        return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head>"
                f"<body>{''.join(body)}</body></html>")

    def write(self, path: str | Path) -> Path:
        """Write the report to ``path`` (parents created) and return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.html(), encoding="utf-8")
        return path
