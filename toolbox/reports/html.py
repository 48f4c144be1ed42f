"""Markdown reports as self-contained HTML (tables and PNG figures embedded), for every report."""

from __future__ import annotations

import base64
import re

_LINK = re.compile(r"(?<!!)\[([^\]]+)\]\(([^)\s]+)\)")
"""An inline Markdown link ``[text](target)`` (not an image)."""


def _inline(text: str) -> str:
    """A line's inline Markdown links as HTML anchors (targets relative to the report's folder)."""
    return _LINK.sub(lambda m: f'<a href="{m.group(2)}">{m.group(1)}</a>', text)


def markdown_html(md: str, figs: dict[str, bytes]) -> str:
    """A self-contained HTML version of the Markdown report (tables and figures embedded; inline links,
    e.g. to an animation beside the report, become anchors)."""
    body, in_table = [], False
    for line in md.splitlines():
        if not line.startswith("!["):
            line = _inline(line)
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-: "):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
                body.append("<tr>" + "".join(f"<th>{c}</th>" for c in cells) + "</tr>")
            else:
                body.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("!["):
            name = line[line.index("(") + 1 : line.index(")")]
            data = base64.b64encode(figs[name]).decode()
            body.append(f'<p><img alt="{name}" src="data:image/png;base64,{data}"></p>')
        elif line.startswith("## "):
            body.append(f"<h2>{line[3:]}</h2>")
        elif line.startswith("# "):
            body.append(f"<h1>{line[2:]}</h1>")
        elif line.startswith("- "):
            body.append(f"<li>{line[2:]}</li>")
        elif line.strip():
            body.append(f"<p>{line}</p>")
    if in_table:
        body.append("</table>")
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:2em auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #999;padding:0.2em 0.6em}img{max-width:100%}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><style>{style}</style></head><body>"
        + "\n".join(body)
        + "</body></html>\n"
    )
