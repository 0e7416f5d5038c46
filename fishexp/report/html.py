"""Self-contained HTML pages: inline style, PNG figures embedded as ``data:`` URIs, no script and
no network fetch, so a page opens from a ``file:`` URL anywhere. Every text is escaped."""

from __future__ import annotations

import base64
import html
from collections.abc import Iterable, Sequence
from pathlib import Path

STYLE = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; color: #1d2430; background: #fff; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.6em;
  border-bottom: 1px solid #dde3ea; padding-bottom: 0.2em; }
.sub { color: #5a6575; margin-top: 0; }
.cards { display: flex; flex-wrap: wrap; gap: 0.8em; margin: 1em 0; }
.card { border: 1px solid #dde3ea; border-radius: 6px; padding: 0.6em 0.9em; min-width: 11em;
        background: #f7f9fb; }
.card .k { font-size: 0.8em; color: #5a6575; } .card .v { font-size: 1.35em; font-weight: 600; }
.status { display: inline-block; padding: 0.1em 0.6em; border-radius: 4px; font-weight: 600; }
.ok { background: #dff5e3; color: #1b6b2c; } .failed { background: #fde2e1; color: #9b1c1c; }
.interrupted, .running, .pending { background: #fff4d6; color: #7a5a00; }
.error { border-left: 4px solid #c0392b; background: #fdecea; padding: 0.6em 1em; white-space: pre-wrap; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0; }
th, td { border: 1px solid #dde3ea; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f0f3f6; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.best td { background: #eef8ee; } td.best { font-weight: 700; background: #dff5e3; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eef1f4; }
figcaption { color: #3c4656; font-size: 0.92em; margin-top: 0.3em; }
pre { background: #f7f9fb; border: 1px solid #dde3ea; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
"""


def esc(text: object) -> str:
    return html.escape(str(text), quote=True)


def page(title: str, body: Iterable[str]) -> str:
    """A whole page."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{esc(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")


def status_badge(status: object) -> str:
    s = str(status)
    return f'<span class="status {esc(s)}">{esc(s)}</span>'


def cards(items: Sequence[tuple[str, str]]) -> str:
    """Headline figures as cards: ``(label, formatted value)``."""
    inner = "".join(f'<div class="card"><div class="k">{esc(k)}</div><div class="v">{esc(v)}</div></div>'
                    for k, v in items)
    return f'<div class="cards">{inner}</div>'


def table(header: Sequence[str], rows: Iterable[Sequence[str]], numeric: Sequence[bool] | None = None,
          row_classes: Sequence[str] | None = None, raw: bool = False) -> str:
    """A table of already formatted cells (``raw``: cells are HTML, else they are escaped)."""
    cell = (lambda c: c) if raw else esc
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    out = [f"<table><thead><tr>{head}</tr></thead><tbody>"]
    for i, row in enumerate(rows):
        cls = f' class="{row_classes[i]}"' if row_classes and row_classes[i] else ""
        tds = "".join(f'<td{" class=num" if numeric and numeric[j] else ""}>{cell(c)}</td>'
                      for j, c in enumerate(row))
        out.append(f"<tr{cls}>{tds}</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def embedded_png(path: Path) -> str:
    """``<img>`` of a PNG file as a ``data:`` URI."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{esc(Path(path).name)}" src="data:image/png;base64,{data}">'


def figure(img: str, caption: str) -> str:
    return f"<figure>{img}<figcaption>{esc(caption)}</figcaption></figure>"


def link(href: str, text: str | None = None) -> str:
    """A relative link (never a network address)."""
    return f'<a href="{esc(href)}">{esc(text or href)}</a>'


def pre(text: str) -> str:
    return f"<pre>{esc(text)}</pre>"
