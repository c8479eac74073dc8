"""The study's report as ONE self-contained HTML page.

:func:`write_report_html` writes a page with no external reference at all (no CSS, script,
font or image file; every figure is embedded as a base64 PNG data URI), so it can be
mailed, archived or opened offline. Sections: the specification, the tables, the figures,
the timings, the software versions and the commit.

Tables arrive as GitHub-style Markdown pipe tables; :func:`markdown_table_to_html` turns
them into HTML tables (escaping every cell) — a small parser of its own, no dependency.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from pathlib import Path
from typing import Any, Iterable

from .._io import atomic_path

__all__ = ["markdown_table_to_html", "write_report_html"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

_SEPARATOR_CELL = re.compile(r"^\s*(:?)-+(:?)\s*$")

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", Arial,
       sans-serif; color: #222; background: #fff; margin: 0; line-height: 1.45; }
main { max-width: 1100px; margin: 0 auto; padding: 24px 32px 64px; }
h1 { font-size: 1.7em; margin: 0.2em 0 0.1em; }
h2 { font-size: 1.3em; margin-top: 2.2em; padding-bottom: 0.25em; border-bottom: 1px solid #ddd; }
h3 { font-size: 1.08em; margin: 1.6em 0 0.5em; }
nav { font-size: 0.92em; color: #555; margin-bottom: 1em; }
nav a { color: #2c6fbb; text-decoration: none; margin-right: 1.1em; }
.sub { color: #666; margin: 0 0 1.2em; }
table { border-collapse: collapse; margin: 0.4em 0 1em; font-size: 0.9em;
        font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #d8d8d8; padding: 4px 9px; vertical-align: top; }
th { background: #f4f6f8; font-weight: 600; }
tbody tr:nth-child(even) td { background: #fafbfc; }
table.kv th { text-align: left; white-space: nowrap; }
table.kv table { margin: 0; font-size: 1em; }
.scroll { overflow-x: auto; }
pre { background: #f6f8fa; border: 1px solid #e3e6e9; padding: 8px 10px; margin: 0;
      font-size: 0.88em; white-space: pre-wrap; }
code { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
figure { margin: 1.2em 0 2em; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; display: block; }
figcaption { font-size: 0.9em; color: #444; margin-top: 0.5em; max-width: 60em; }
.note { color: #8a5a00; background: #fff8e6; border: 1px solid #f0dca0; padding: 6px 10px; }
.muted { color: #777; }
"""


# ----------------------------------------------------------------------------- markdown


def _inline(text: str) -> str:
    """Escape ``text`` for HTML and render Markdown ``**bold**`` and ```code```."""
    out = []
    for i, piece in enumerate(re.split(r"(`[^`]*`)", text)):
        if i % 2:
            out.append(f"<code>{html.escape(piece[1:-1])}</code>")
        else:
            e = html.escape(piece)
            e = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", e)
            out.append(e)
    return "".join(out)


def _split_row(line: str) -> list[str]:
    """Cells of one pipe-table row (outer pipes optional, ``\\|`` is a literal pipe)."""
    s = line.strip()
    if s.startswith("|"):
        s = s[1:]
    if s.endswith("|") and not s.endswith("\\|"):
        s = s[:-1]
    cells, cur, i = [], [], 0
    while i < len(s):
        ch = s[i]
        if ch == "\\" and i + 1 < len(s) and s[i + 1] == "|":
            cur.append("|")
            i += 2
            continue
        if ch == "|":
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
        i += 1
    cells.append("".join(cur).strip())
    return cells


def _alignments(line: str) -> list[str | None] | None:
    """Alignments of a separator row (``|---|:--:|``), or None if it is not one."""
    if "-" not in line or not set(line.strip()) <= set("|:- \t"):
        return None
    out: list[str | None] = []
    for cell in _split_row(line):
        m = _SEPARATOR_CELL.match(cell)
        if not m:
            return None
        left, right = m.group(1), m.group(2)
        out.append("center" if left and right else "right" if right else "left" if left else None)
    return out


def _table_html(header: list[str], aligns: list[str | None], rows: list[list[str]]) -> str:
    n = len(header)
    aligns = (aligns + [None] * n)[:n]

    def cell(tag: str, text: str, a: str | None) -> str:
        style = f' style="text-align:{a}"' if a else ""
        return f"<{tag}{style}>{_inline(text)}</{tag}>"

    head = "".join(cell("th", h, a) for h, a in zip(header, aligns))
    body = []
    for r in rows:
        r = (r + [""] * n)[:n]  # like GitHub: pad short rows, drop extra cells
        body.append("<tr>" + "".join(cell("td", c, a) for c, a in zip(r, aligns)) + "</tr>")
    return (f'<div class="scroll"><table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n'
            + "\n".join(body) + "\n</tbody></table></div>")


def markdown_table_to_html(text: str) -> str:
    """HTML of Markdown text made of GitHub-style pipe tables (and plain lines around them).

    A table is a header row, a separator row (``|---|:---:|---:|``, giving each column's
    alignment) and the body rows up to the first line without a pipe. Every cell is HTML
    escaped; ``**bold**`` and ```code``` are kept. Other non-blank lines become paragraphs
    (``#`` headings become ``<h4>``). Returns the HTML fragment.
    """
    lines = str(text).splitlines()
    out: list[str] = []
    para: list[str] = []

    def flush() -> None:
        if para:
            out.append("<p>" + "<br>\n".join(_inline(p) for p in para) + "</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        aligns = _alignments(lines[i + 1]) if i + 1 < len(lines) and "|" in line else None
        if aligns is not None:
            flush()
            header = _split_row(line)
            rows = []
            i += 2
            while i < len(lines) and lines[i].strip() and "|" in lines[i]:
                rows.append(_split_row(lines[i]))
                i += 1
            out.append(_table_html(header, aligns, rows))
            continue
        s = line.strip()
        if not s:
            flush()
        elif s.startswith("#"):
            flush()
            out.append(f"<h4>{_inline(s.lstrip('#').strip())}</h4>")
        else:
            para.append(s)
        i += 1
    flush()
    return "\n".join(out)


# ----------------------------------------------------------------------------- values


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (str, int, float, bool))


def _fmt(v: Any) -> str:
    if v is None:
        return '<span class="muted">—</span>'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if not math.isfinite(v):
            return html.escape(str(v))
        return html.escape(f"{v:.4g}" if (v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5))
                           else f"{v:.6g}")
    return html.escape(str(v))


def _json(v: Any) -> str:
    return html.escape(json.dumps(v, indent=2, ensure_ascii=False, default=str))


def _value_html(v: Any, depth: int = 0) -> str:
    """A readable rendering of a JSON-like value (nested dicts become nested tables)."""
    if _scalar(v):
        return _fmt(v)
    if isinstance(v, (list, tuple)):
        if all(_scalar(x) for x in v):
            return ", ".join(_fmt(x) for x in v) if v else '<span class="muted">(none)</span>'
        if depth < 2 and all(isinstance(x, dict) for x in v):
            keys: list[str] = []
            for x in v:
                keys += [str(k) for k in x if str(k) not in keys]
            head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
            rows = []
            for x in v:
                sx = {str(k): val for k, val in x.items()}
                rows.append("<tr>" + "".join(
                    f"<td>{_value_html(sx[k], depth + 1) if k in sx else ''}</td>" for k in keys)
                    + "</tr>")
            return (f'<div class="scroll"><table><thead><tr>{head}</tr></thead><tbody>'
                    + "".join(rows) + "</tbody></table></div>")
        if all(isinstance(x, dict) for x in v):  # deep: one compact line per item
            return "<br>".join(
                f"<code>{html.escape(json.dumps(x, ensure_ascii=False, default=str))}</code>"
                for x in v)
        return f"<pre>{_json(v)}</pre>"
    if isinstance(v, dict):
        if depth >= 3:
            return f"<pre>{_json(v)}</pre>"
        if not v:
            return '<span class="muted">(empty)</span>'
        rows = "".join(
            f"<tr><th>{html.escape(str(k))}</th><td>{_value_html(x, depth + 1)}</td></tr>"
            for k, x in v.items())
        return f'<table class="kv"><tbody>{rows}</tbody></table>'
    return html.escape(str(v))


# ----------------------------------------------------------------------------- figures


def _figure_groups(figures: Iterable[Path]) -> list[tuple[str, list[Path]]]:
    """Figures by name (the same figure as PNG and SVG is one figure), in first order."""
    groups: dict[tuple[str, str], list[Path]] = {}
    for f in figures:
        p = Path(f)
        groups.setdefault((str(p.parent), p.stem), []).append(p)
    return [(stem, paths) for (_, stem), paths in groups.items()]


def _figure_html(stem: str, paths: list[Path]) -> str:
    try:
        from .figures import CAPTIONS, TITLES
    except ImportError:  # pragma: no cover - the figures' dependencies are missing
        CAPTIONS, TITLES = {}, {}
    pngs = [p for p in paths if p.suffix.lower() == ".png"]
    candidates = pngs or [p.with_suffix(".png") for p in paths]
    data = None
    for p in candidates:
        try:
            b = p.read_bytes()
        except OSError:
            continue
        if b.startswith(PNG_SIGNATURE):
            data = b
            break
    caption = html.escape(CAPTIONS.get(stem, ""))
    others = sorted({p.name for p in paths if p.suffix.lower() != ".png"})
    also = (f' <span class="muted">(also as {", ".join(html.escape(o) for o in others)})</span>'
            if others else "")
    title = html.escape(TITLES.get(stem, stem.replace("_", " ")))
    if data is None:
        return (f'<figure id="fig-{html.escape(stem)}"><h3>{title}</h3>'
                f'<p class="note">figure {html.escape(stem)}: no PNG to show</p></figure>')
    b64 = base64.b64encode(data).decode("ascii")
    return (f'<figure id="fig-{html.escape(stem)}"><h3>{title}</h3>'
            f'<img src="data:image/png;base64,{b64}" alt="{title}">'
            f"<figcaption>{caption}{also}</figcaption></figure>")


# ----------------------------------------------------------------------------- page


def write_report_html(
    path: Path,
    title: str,
    spec: dict,
    tables: list[tuple[str, str]],
    figures: list[Path],
    timings: dict,
    versions: dict,
    commit: str | None,
) -> Path:
    """Write the study's report: one self-contained HTML page; return its path.

    Parameters
    ----------
    path:
        The page to write (atomically; an existing page is replaced).
    title:
        The page's title.
    spec:
        The study's specification (a JSON-like dict), shown as a table.
    tables:
        ``(title, Markdown pipe table)`` pairs, shown in order.
    figures:
        Figure files; the same figure as ``.png`` and ``.svg`` is shown once, from its
        PNG, embedded as a data URI (a figure without a readable PNG gets a note).
    timings, versions:
        Dicts shown as tables (seconds of the study's stages; software versions).
    commit:
        The source commit, or None when unknown.
    """
    t = html.escape(str(title))
    sections: list[tuple[str, str, str]] = []
    sections.append(("spec", "Specification", _value_html(dict(spec or {}))))
    tbl = []
    for name, md in tables or []:
        tbl.append(f"<h3>{html.escape(str(name))}</h3>\n{markdown_table_to_html(md)}")
    sections.append(("tables", "Tables",
                     "\n".join(tbl) or '<p class="muted">No table.</p>'))
    figs = [_figure_html(stem, paths) for stem, paths in _figure_groups(figures or [])]
    sections.append(("figures", "Figures", "\n".join(figs) or '<p class="muted">No figure.</p>'))
    sections.append(("timings", "Timings", _value_html(dict(timings or {}))))
    sections.append(("versions", "Software versions", _value_html(dict(versions or {}))))
    c = (f"<p>Commit <code>{html.escape(str(commit))}</code></p>" if commit
         else '<p class="muted">Commit unknown (not run from a git checkout).</p>')
    sections.append(("commit", "Commit", c))

    nav = " ".join(f'<a href="#{sid}">{html.escape(name)}</a>' for sid, name, _ in sections)
    body = "\n".join(f'<section id="{sid}">\n<h2>{html.escape(name)}</h2>\n{content}\n</section>'
                     for sid, name, content in sections)
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{t}</title>
<style>{_CSS}</style>
</head>
<body>
<main>
<h1>{t}</h1>
<p class="sub">Error-feedback model for output correction in bilateral control-based imitation
learning (Sato et al.), simulated reproduction.</p>
<nav>{nav}</nav>
{body}
</main>
</body>
</html>
"""
    p = Path(path)
    with atomic_path(p, overwrite=True) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return p
