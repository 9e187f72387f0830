"""A self-contained HTML page per report: headline numbers, tables and images linked by relative path."""
from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from core.atomic import atomic_write_text

_STYLE = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
img,video{max-width:100%;border:1px solid #ddd;margin:.3em 0}.warn{color:#a40}.muted{color:#777}
.verdict{border:2px solid;border-radius:6px;padding:.6em 1em;margin:1em 0}.verdict h2{margin:0;border:0}
.verdict.OK{border-color:#2a7d2a;background:#eef8ee}.verdict.check{border-color:#c08000;background:#fff7e6}
.verdict.redo{border-color:#b02020;background:#fdeeee}.verdict li{margin:.35em 0}
.lvl{font-weight:bold;text-transform:uppercase;font-size:.8em;padding:0 .3em;border-radius:3px;color:#fff}
.lvl.redo{background:#b02020}.lvl.check{background:#c08000}.lvl.note{background:#777}.todo{color:#333}
"""


@dataclass
class HtmlReport:
    """Build a page section by section, then `write(path)`; images are linked relative to the page."""

    title: str
    parts: list[str] = field(default_factory=list)
    linked: list[str] = field(default_factory=list)  # relative paths of every image/video the page links

    def heading(self, text: str) -> None:
        self.parts.append(f"<h2>{html.escape(text)}</h2>")

    def paragraph(self, text: str, cls: str | None = None) -> None:
        attr = f' class="{cls}"' if cls else ""
        self.parts.append(f"<p{attr}>{html.escape(text)}</p>")

    def table(self, header: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
        head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in row) + "</tr>" for row in rows)
        self.parts.append(f"<table><tr>{head}</tr>{body}</table>")

    def image(self, rel_path: str, caption: str = "") -> None:
        self.linked.append(rel_path)
        cap = f"<div class='muted'>{html.escape(caption)}</div>" if caption else ""
        self.parts.append(f"<figure><img src='{html.escape(rel_path)}' alt='{html.escape(caption)}'>{cap}</figure>")

    def verdict(self, level: str, headline: str, findings: Sequence[tuple[str, str, str]]) -> None:
        """A coloured box: level OK / check / redo, the headline, then (level, what was seen, what to do)."""
        items = "".join(f"<li><span class='lvl {html.escape(lv)}'>{html.escape(lv)}</span> {html.escape(what)}"
                        f"<br><span class='todo'>&rarr; {html.escape(todo)}</span></li>" for lv, what, todo in findings)
        self.parts.append(f"<div class='verdict {html.escape(level)}'><h2>{html.escape(headline)}</h2>"
                          + (f"<ul>{items}</ul>" if items else "") + "</div>")

    def video(self, rel_path: str, caption: str = "") -> None:
        # muted + autoplay: browsers only start muted videos by themselves; preload so the first frame shows
        self.linked.append(rel_path)
        self.parts.append(
            f"<figure><video controls loop muted autoplay playsinline preload='auto' src='{html.escape(rel_path)}'>"
            "</video>"
            f"<div class='muted'><a href='{html.escape(rel_path)}'>{html.escape(caption or rel_path)}</a></div></figure>"
        )

    def render(self) -> str:
        return (
            "<!doctype html><html><head><meta charset='utf-8'>"
            f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style></head><body>"
            f"<h1>{html.escape(self.title)}</h1>" + "\n".join(self.parts) + "</body></html>\n"
        )

    def write(self, path: str | Path) -> Path:
        return atomic_write_text(path, self.render())


def _fmt(value: object) -> str:
    if isinstance(value, float):
        if value != value:  # NaN
            return "-"
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:,.0f}"
    return str(value)
