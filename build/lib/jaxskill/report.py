"""One self-contained HTML page of a run: tables, figures and the rollout animation, readable offline.

:func:`write_html` embeds every image (PNG, GIF, JPEG, SVG) as a base64 ``data:`` URI, writes tables as
HTML tables and keeps its style and its one small script inline: the page refers to nothing outside
itself (no http(s) URLs, no external CSS or JavaScript), so it can be mailed or archived as one file.
The inline script records, once the page has loaded, whether every image decoded (its natural size) in
the element ``#image-check``; a headless browser's ``--dump-dom`` shows it.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

__all__ = ["write_html", "render_html", "data_uri", "html_table"]

_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".svg": "image/svg+xml"}

_STYLE = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 24px auto; max-width: 1150px;
       color: #1d2330; background: #ffffff; line-height: 1.4; }
h1 { font-size: 24px; border-bottom: 3px solid #1f4e79; padding-bottom: 6px; }
h2 { font-size: 19px; color: #1f4e79; margin-top: 28px; }
table { border-collapse: collapse; margin: 10px 0 18px 0; font-size: 13px; }
th { background: #1f4e79; color: #ffffff; padding: 5px 9px; text-align: left; }
td { border: 1px solid #c9d1dc; padding: 4px 9px; text-align: right; }
td:first-child { text-align: left; }
tr:nth-child(even) td { background: #f1f4f8; }
figure { margin: 12px 0 22px 0; }
figure img { max-width: 100%; border: 1px solid #d5dbe3; }
figcaption { font-size: 13px; color: #4a5568; margin-top: 4px; }
pre { background: #f6f8fa; padding: 10px; font-size: 11px; overflow-x: auto; }
.note { font-size: 13px; color: #4a5568; }
#image-check { display: none; }
"""

# Writes "<decoded>/<total>" and each image's natural size into #image-check once everything has loaded.
_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = document.querySelectorAll('img'), ok = 0, sizes = [];
  for (var i = 0; i < imgs.length; i++) {
    var im = imgs[i];
    if (im.complete && im.naturalWidth > 0) { ok++; }
    sizes.push(im.naturalWidth + 'x' + im.naturalHeight);
  }
  var out = document.getElementById('image-check');
  out.setAttribute('data-decoded', ok);
  out.setAttribute('data-total', imgs.length);
  out.textContent = 'decoded ' + ok + '/' + imgs.length + ': ' + sizes.join(' ');
});
"""


def data_uri(path) -> str:
    """``data:<mime>;base64,...`` of an image file (by its suffix: .png, .gif, .jpg, .jpeg, .svg)."""
    path = Path(path)
    mime = _MIME.get(path.suffix.lower())
    if mime is None:
        raise ValueError(f"images must be {sorted(_MIME)} files, got {path.name!r}.")
    if not path.is_file():
        raise ValueError(f"image file not found: {str(path)!r}.")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _cell(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan"
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    if isinstance(v, (list, tuple)):
        return ", ".join(_cell(x) for x in v)
    return str(v)


def html_table(table) -> str:
    """An HTML table from a list of row dicts (columns = the union of their keys, in order), a dict of
    row name -> dict (the name becomes the first column) or ``{"columns": [...], "rows": [[...], ...]}``."""
    if isinstance(table, dict) and set(table) == {"columns", "rows"}:
        columns, rows = list(table["columns"]), [list(r) for r in table["rows"]]
    else:
        if isinstance(table, dict):
            table = [{"": name, **row} for name, row in table.items()]
        if not isinstance(table, list) or not all(isinstance(r, dict) for r in table):
            raise TypeError("a table must be a list of row dicts, a dict of name -> row dict or "
                            f"{{'columns': [...], 'rows': [...]}}, got {type(table).__name__}.")
        columns = []
        for r in table:
            columns += [k for k in r if k not in columns]
        rows = [[r.get(c, "") for c in columns] for r in table]
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(v))}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _items(arg, kind):
    """A dict caption -> path, a list of paths or (path, caption) pairs, or one path -> [(path, caption)]."""
    if arg is None:
        return []
    if isinstance(arg, (str, Path)):
        return [(Path(arg), "")]
    if (isinstance(arg, tuple) and len(arg) == 2 and isinstance(arg[1], str)
            and Path(arg[1]).suffix.lower() not in _MIME):
        return [(Path(arg[0]), arg[1])]
    if isinstance(arg, dict):
        return [(Path(p), str(c)) for c, p in arg.items()]
    out = []
    for it in arg:
        if isinstance(it, (str, Path)):
            out.append((Path(it), ""))
        elif isinstance(it, (tuple, list)) and len(it) == 2:
            out.append((Path(it[0]), str(it[1])))
        else:
            raise TypeError(f"{kind} entries must be paths or (path, caption) pairs, got {it!r}.")
    return out


def render_html(results: dict | None = None, *, title: str = "jaxskill report", intro: str = "", images=None,
                tables=None, animation=None, raw_results: bool = True) -> str:
    """The page as a string (see :func:`write_html`)."""
    parts = [f"<h1>{html.escape(title)}</h1>"]
    if intro:
        parts.append(f"<p class='note'>{html.escape(intro)}</p>")
    for name, table in (tables or {}).items():
        parts.append(f"<h2>{html.escape(str(name))}</h2>")
        if isinstance(table, tuple) and len(table) == 2 and isinstance(table[1], str):
            table, note = table
            parts.append(f"<p class='note'>{html.escape(note)}</p>")
        parts.append(html_table(table))
    anims = _items(animation, "animation")
    if anims:
        parts.append("<h2>Rollout animation</h2>")
    for p, caption in anims:
        parts.append(f"<figure><img alt='{html.escape(caption or p.name)}' src='{data_uri(p)}'>"
                     f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    figs = _items(images, "images")
    if figs:
        parts.append("<h2>Figures</h2>")
    for p, caption in figs:
        parts.append(f"<figure><img alt='{html.escape(caption or p.name)}' src='{data_uri(p)}'>"
                     f"<figcaption>{html.escape(caption)} <code>{html.escape(p.name)}</code></figcaption></figure>")
    if results is not None and raw_results:
        text = json.dumps(results, indent=1, default=str)
        parts.append("<h2>All results</h2><details><summary>results (JSON)</summary>"
                     f"<pre>{html.escape(text)}</pre></details>")
    parts.append("<div id='image-check'></div>")
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='viewport' content='width=device-width, initial-scale=1'><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style></head><body>\n" + "\n".join(parts)
            + f"\n<script>{_SCRIPT}</script>\n</body></html>\n")


def write_html(out_dir, results: dict | None = None, *, images=None, tables=None, animation=None,
               title: str = "jaxskill report", intro: str = "", filename: str = "report.html",
               raw_results: bool = True) -> Path:
    """Write ``out_dir/filename``: one self-contained HTML page, atomically.

    Args:
        out_dir: the output folder (created if missing).
        results: the run's results dict, shown in full (collapsed) at the end when ``raw_results``.
        images: figures: dict caption -> path, or a list of paths / ``(path, caption)`` pairs.
        tables: dict section title -> table (see :func:`html_table`), or -> ``(table, note)``.
        animation: a GIF (path, ``(path, caption)`` or a list of them), shown before the figures.
        title, intro: page title and a paragraph under it.

    Returns:
        The written path.
    """
    from .io import atomic_write

    page = render_html(results, title=title, intro=intro, images=images, tables=tables, animation=animation,
                       raw_results=raw_results)
    return atomic_write(Path(out_dir) / filename, lambda tmp: Path(tmp).write_text(page, encoding="utf-8"))
