"""Self-contained HTML reports: the figures embedded as base64 PNG data URIs.

One file, no external assets, so a report can be mailed or attached as it is.
"""
from __future__ import annotations

import base64
import html
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ['data_uri', 'figure_html', 'table_html', 'summary_rows', 'page',
           'write_run_report', 'fmt']

CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto;
       max-width: 1200px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.3em; margin-top: 2em;
  border-bottom: 1px solid #ccc; } h3 { font-size: 1.1em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left;
         vertical-align: top; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.met { background: #e3f5e1; } .notmet { background: #fbe3e1; } .na { background: #f4f4f4; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; }
code, pre { background: #f6f6f6; padding: 0.1em 0.3em; }
pre { padding: 0.6em; overflow-x: auto; }
.small { font-size: 0.85em; color: #555; }
"""


def data_uri(png: Path) -> str:
    return 'data:image/png;base64,' + base64.b64encode(Path(png).read_bytes()).decode('ascii')


def figure_html(png: Path, caption: str = '') -> str:
    cap = f'<figcaption>{html.escape(caption)}</figcaption>' if caption else ''
    return (f'<figure><img alt="{html.escape(Path(png).stem)}" src="{data_uri(png)}">'
            f'{cap}</figure>')


def fmt(value: Any) -> str:
    """Numbers to 4 significant digits, lists element-wise, None as a dash."""
    if value is None:
        return '–'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return f'{value:.4g}'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(fmt(v) for v in value) + ']'
    if isinstance(value, dict):
        return json.dumps(value, default=str)
    return str(value)


def table_html(header: Sequence[str], rows: Iterable[Sequence[Any]],
               row_classes: Iterable[str] | None = None, raw_columns: Sequence[int] = ()
               ) -> str:
    """A table; cells are escaped unless their column is in ``raw_columns``."""
    classes = list(row_classes) if row_classes is not None else None
    out = ['<table><thead><tr>', *(f'<th>{html.escape(h)}</th>' for h in header),
           '</tr></thead><tbody>']
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ''
        out.append(f'<tr{cls}>')
        for j, cell in enumerate(row):
            text = str(cell) if j in raw_columns else html.escape(fmt(cell))
            num = ' class="num"' if isinstance(cell, (int, float)) and \
                not isinstance(cell, bool) else ''
            out.append(f'<td{num}>{text}</td>')
        out.append('</tr>')
    out.append('</tbody></table>')
    return ''.join(out)


def summary_rows(summary: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """A summary flattened one level (``timing.latency_ms`` etc.)."""
    rows = []
    for key, value in summary.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                rows.append((f'{key}.{sub}', v))
        else:
            rows.append((key, value))
    return rows


def page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<title>{html.escape(title)}</title><style>{CSS}</style></head>'
            f'<body><h1>{html.escape(title)}</h1>\n{body}\n</body></html>\n')


def write_run_report(path: Path, title: str, summary: Mapping[str, Any],
                     figures: Sequence[tuple[Path, str]],
                     sections: Sequence[tuple[str, str]] = ()) -> Path:
    """Figures, then the metrics table, then extra ``(heading, html)`` sections."""
    body = ['<h2>Figures</h2>']
    body += [figure_html(png, caption) for png, caption in figures]
    body.append('<h2>Metrics</h2>')
    body.append(table_html(('metric', 'value'), summary_rows(summary)))
    for heading, content in sections:
        body.append(f'<h2>{html.escape(heading)}</h2>{content}')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page(title, '\n'.join(body)))
    return path
