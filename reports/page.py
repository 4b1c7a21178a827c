"""The HTML pieces both report pages use: the style sheet, a table, a relative link.

:mod:`hil_reports.html` (the campaign page) and :mod:`hil_reports.run_report` (one run's page)
stand on this module and never import each other.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

from hil_reports.tables import Link, TableModel, format_cell

CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f0f0f0} td.text{text-align:left}
tr.fail td{background:#fde8e8} tr.pass td{background:#eaf7ea}
.note{color:#666;font-size:0.85em} img{max-width:100%;border:1px solid #ddd}
code{background:#f4f4f4;padding:0 3px}
"""


def _cell_html(v) -> tuple[str, bool]:
    if isinstance(v, Link):
        return f'<a href="{html.escape(v.href)}">{html.escape(v.text)}</a>', True
    if isinstance(v, (list, tuple)):
        return " ".join(_cell_html(x)[0] for x in v), True
    is_text = not isinstance(v, (int, float)) or isinstance(v, bool)
    return html.escape(format_cell(v)), is_text


def render_table(t: TableModel) -> str:
    """One table as HTML (``<table id=...>``), cells formatted by :func:`format_cell`."""
    out = [f'<h3 id="h-{t.key}">{html.escape(t.title)}</h3>']
    if t.note:
        out.append(f'<p class="note">{html.escape(t.note)}</p>')
    out.append(f'<table id="{t.key}"><thead><tr>'
               + "".join(f"<th>{html.escape(c)}</th>" for c in t.columns) + "</tr></thead><tbody>")
    for row in t.rows:
        cls = ""
        if "verdict" in t.columns:
            v = str(row[t.columns.index("verdict")])
            cls = ' class="fail"' if v.startswith("FAIL") else ' class="pass"' if v.startswith("pass") else ""
        cells = []
        for v in row:
            text, is_text = _cell_html(v)
            cells.append(f'<td class="text">{text}</td>' if is_text else f"<td>{text}</td>")
        out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def rel_path(path: Path, out_dir: Path) -> str:
    """``path`` relative to ``out_dir`` in POSIX form (links that survive moving the whole tree)."""
    return Path(os.path.relpath(path, out_dir)).as_posix()
