"""Robustness maps from a sweep's table: heatmaps, line plots with 95 % CI, an HTML page.

For each combination of the axes that are neither plotted nor panels (e.g. the law),
one figure; in it one panel per combination of the ``maps.panels`` axes.  Over the
seeds of a point: the heatmap shows the median of the worst joint's rms error and the
share of stable runs (summary.py's ``stable``), and the stability boundary (stable
share 0.5) is drawn on both; the line plot shows the mean rms error with its 95 %
t-interval (rehab_analysis.stats.mean_ci95).
"""
from __future__ import annotations

import html
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rehab_analysis.stats import mean_ci95
from rehab_sweep.spec import Sweep, is_number
from rehab_sweep.table import read_table

__all__ = ['write_maps', 'cell_statistics']

RMS = 'worst-joint rms error [mrad]'


def _levels(values: list[Any]) -> list[Any]:
    distinct = list(dict.fromkeys(values))
    return sorted(distinct) if all(is_number(v) for v in distinct) else distinct


def _label(value: Any) -> str:
    return f'{value:g}' if is_number(value) else str(value)


def _rows(directory: Path) -> list[dict]:
    rows = read_table(directory).to_pylist()
    for r in rows:
        r['_rms_mrad'] = 1e3 * max(r.get('rms_error_rad_1', math.nan),
                                   r.get('rms_error_rad_2', math.nan))
    return rows


def cell_statistics(rows: list[dict]) -> dict[str, float]:
    """Over the seeds of one cell: stable share, median / mean / 95 % CI of the rms."""
    rms = np.array([r['_rms_mrad'] for r in rows], dtype=float)
    finite = rms[np.isfinite(rms)]
    mean, half = mean_ci95(finite) if len(finite) else (math.nan, math.nan)
    return {'stable_share': float(np.mean([bool(r['stable']) for r in rows])),
            'median_rms_mrad': float(np.median(finite)) if len(finite) else math.nan,
            'mean_rms_mrad': float(mean), 'ci95_rms_mrad': float(half), 'n': len(rows)}


def _group(rows: list[dict], names: list[str]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r[n] for n in names), []).append(r)
    return out


def _figure_sets(sweep: Sweep, rows: list[dict], plotted: list[str]):
    """(title, figure key, [(panel title, rows)]) per figure."""
    panels = [n for n in sweep.spec.maps.panels if n not in plotted]
    varied = [n for n in sweep.axis_names
              if n not in plotted and n not in panels and len(_levels([r[n] for r in rows])) > 1]
    for fkey, frows in _group(rows, varied).items():
        title = ', '.join(f'{n} = {_label(v)}' for n, v in zip(varied, fkey, strict=True))
        levels = [_levels([r[n] for r in frows]) for n in panels]
        cells = []
        for combo in itertools.product(*levels):
            prows = [r for r in frows if all(r[n] == v for n, v in zip(panels, combo,
                                                                      strict=True))]
            if prows:
                cells.append((', '.join(f'{n} = {_label(v)}' for n, v in
                                        zip(panels, combo, strict=True)), prows))
        yield title, fkey, cells


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 2 if n <= 4 else 3)
    return math.ceil(n / cols), cols


def _slug(parts) -> str:
    text = '_'.join(_label(p) for p in parts) or 'all'
    return ''.join(c if c.isalnum() or c in '-_.' else '-' for c in text)


def _heatmaps(sweep: Sweep, rows: list[dict], out: Path) -> list[Path]:
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    xname, yname = sweep.spec.maps.heatmap
    paths = []
    for title, fkey, cells in _figure_sets(sweep, rows, [xname, yname]):
        for what in ('rms', 'stable'):
            nr, nc = _grid(len(cells))
            fig, axes = plt.subplots(nr, nc, figsize=(3.6 * nc + 0.8, 2.9 * nr + 0.6),
                                     squeeze=False, layout='constrained')
            for ax in axes.flat[len(cells):]:
                ax.set_visible(False)
            image = None
            for ax, (ptitle, prows) in zip(axes.flat, cells, strict=False):
                xs = _levels([r[xname] for r in prows])
                ys = _levels([r[yname] for r in prows])
                value = np.full((len(ys), len(xs)), np.nan)
                share = np.full((len(ys), len(xs)), np.nan)
                for (x, y), crows in _group(prows, [xname, yname]).items():
                    s = cell_statistics(crows)
                    i, j = ys.index(y), xs.index(x)
                    share[i, j] = s['stable_share']
                    value[i, j] = s['median_rms_mrad'] if what == 'rms' else s['stable_share']
                if what == 'rms':
                    shown = np.where(np.isfinite(value) & (value > 0), value, np.nan)
                    image = ax.imshow(shown, origin='lower', aspect='auto', cmap='viridis',
                                      norm=LogNorm(vmin=0.3, vmax=300.0))
                else:
                    image = ax.imshow(value, origin='lower', aspect='auto', cmap='RdYlGn',
                                      vmin=0.0, vmax=1.0)
                if value.size <= 60:        # the figure behind each colour, when legible
                    for (i, j), v in np.ndenumerate(value):
                        if np.isfinite(v):
                            ax.text(j, i, f'{v:.2g}', ha='center', va='center', fontsize=6,
                                    color='white' if what == 'rms' else 'black')
                if len(xs) > 1 and len(ys) > 1 and np.nanmin(share) < 0.5 < np.nanmax(share):
                    ax.contour(np.arange(len(xs)), np.arange(len(ys)), share, levels=[0.5],
                               colors='white' if what == 'rms' else 'black', linewidths=1.5)
                ax.set_xticks(range(len(xs)), [_label(x) for x in xs], fontsize=7)
                ax.set_yticks(range(len(ys)), [_label(y) for y in ys], fontsize=7)
                ax.set_xlabel(xname, fontsize=8)
                ax.set_ylabel(yname, fontsize=8)
                ax.set_title(ptitle, fontsize=8)
            if image is not None:
                fig.colorbar(image, ax=axes, shrink=0.8,
                             label=(f'median {RMS}' if what == 'rms'
                                    else 'stable share of the seeds'))
            fig.suptitle(f'{"rms error" if what == "rms" else "stable share"}: {title}\n'
                         f'(line: stability boundary, stable share 0.5)', fontsize=9)
            path = out / f'heatmap_{what}_{_slug(fkey)}.png'
            fig.savefig(path, dpi=80)
            plt.close(fig)
            paths.append(path)
    return paths


def _lines(sweep: Sweep, rows: list[dict], out: Path) -> list[Path]:
    import matplotlib.pyplot as plt
    paths = []
    for xname in sweep.spec.maps.line:
        if not all(is_number(r[xname]) for r in rows):
            continue
        for title, fkey, cells in _figure_sets(sweep, rows, [xname]):
            fig, ax = plt.subplots(figsize=(6.0, 3.8), layout='constrained')
            for ptitle, prows in cells:
                xs = _levels([r[xname] for r in prows])
                stats = [cell_statistics(crows) for _, crows in
                         sorted(_group(prows, [xname]).items())]
                mean = np.array([s['mean_rms_mrad'] for s in stats])
                half = np.array([s['ci95_rms_mrad'] for s in stats])
                line, = ax.plot(xs, mean, marker='o', markersize=3, label=ptitle or 'all')
                ax.fill_between(xs, mean - np.nan_to_num(half), mean + np.nan_to_num(half),
                                color=line.get_color(), alpha=0.25)
            ax.set_yscale('log')
            ax.set_xlabel(xname)
            ax.set_ylabel(f'mean {RMS}')
            ax.set_title(f'{title or "all runs"} (band: 95 % CI over the seeds)', fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
            path = out / f'line_{_slug([xname, *fkey])}.png'
            fig.savefig(path, dpi=80)
            plt.close(fig)
            paths.append(path)
    return paths


def write_maps(sweep: Sweep, directory: str | Path) -> Path:
    """Draw the spec's maps from DIR's table; write DIR/index.html; return its path."""
    import matplotlib
    matplotlib.use('Agg')
    out = Path(directory)
    rows = _rows(out)
    figures: list[Path] = []
    if rows and sweep.spec.maps.heatmap:
        figures += _heatmaps(sweep, rows, out)
    if rows:
        figures += _lines(sweep, rows, out)
    stable = sum(bool(r['stable']) for r in rows)
    body = [f'<h1>Sweep {html.escape(sweep.spec.description or "")}</h1>',
            f'<p>{len(rows)} runs in the table ({stable} stable), {len(sweep.points)} '
            f'points x {len(sweep.seeds)} seeds in the design; run length '
            f'{sweep.configs[0].run.duration_s:g} s.</p>',
            *[f'<figure><img src="{p.name}"><figcaption>{html.escape(p.stem)}</figcaption>'
              f'</figure>' for p in figures],
            '<h2>Spec</h2>', f'<pre>{html.escape(sweep.text)}</pre>',
            '<h2>Run length</h2>',
            f'<pre>{html.escape(json.dumps({"duration_s": sweep.duration_s}))}</pre>']
    page = out / 'index.html'
    page.write_text('<!doctype html><html><head><meta charset="utf-8"><title>sweep</title>'
                    '<style>body{font-family:sans-serif;max-width:1100px;margin:auto}'
                    'img{max-width:100%}</style></head><body>\n' + '\n'.join(body)
                    + '\n</body></html>\n')
    return page
