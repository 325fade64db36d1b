"""Self-contained HTML reports: the figures embedded as base64 PNG data URIs.

One file, no external assets, so a report can be mailed or attached as it is.
"""
from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rehab_config.registry import law_label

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
        return ', '.join(f'{k} {fmt(v)}' for k, v in value.items())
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


def summary_rows(summary: Mapping[str, Any], prefix: str = '') -> list[tuple[str, Any]]:
    """A summary flattened to one row per value (``timing.latency_ms.p99`` etc.), so a
    table never shows a raw dict."""
    rows = []
    for key, value in summary.items():
        if isinstance(value, Mapping):
            rows += summary_rows(value, f'{prefix}{key}.')
        else:
            rows.append((f'{prefix}{key}', value))
    return rows


def metric_rows(summary: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Summary rows for a reader: errors in mrad, torques in N m, units in the name,
    joint pairs as 'a / b'."""
    rows = []
    for key, value in summary_rows(summary):
        pair = isinstance(value, (list, tuple)) and len(value) == 2 and \
            all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if key.endswith('_rad') and pair:
            rows.append((f'{key.removesuffix("_rad")} [mrad]', _mrad(value)))
        elif key.endswith('_nm') and pair:
            rows.append((f'{key.removesuffix("_nm")} [N m]', _pair(value, 2)))
        elif key.endswith('_ms') and isinstance(value, (int, float)):
            rows.append((f'{key.removesuffix("_ms")} [ms]', fmt(value)))
        elif pair:
            rows.append((key, ' / '.join(fmt(float(v)) for v in value)))
        else:
            rows.append((key, fmt(value)))
    return rows


def page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<title>{html.escape(title)}</title><style>{CSS}</style></head>'
            f'<body><h1>{html.escape(title)}</h1>\n{body}\n</body></html>\n')


def _diag(values) -> str:
    return ', '.join(fmt(float(v)) for v in values)


def run_rows(cfg, configuration: str, commit: str) -> list[tuple[str, str]]:
    """What a reader needs to repeat a run: its configuration, law, gains, seed, commit."""
    gains = cfg.gain_set
    return [('configuration', configuration),
            ('law', cfg.law.label),
            ('scenario', cfg.run.scenario),
            ('gains', f'{cfg.run.gains}: K1 = diag({_diag(gains.k1)}), '
                      f'K2 = diag({_diag(gains.k2)})'),
            ('network', cfg.run.network),
            ('seed', str(cfg.plant.seed)),
            ('duration [s]', fmt(cfg.run.duration_s)),
            ('commit', commit)]


def write_run_report(path: Path, title: str, summary: Mapping[str, Any],
                     figures: Sequence[tuple[Path, str]],
                     sections: Sequence[tuple[str, str]] = (),
                     run: Sequence[tuple[str, str]] = ()) -> Path:
    """The run (``run_rows``), figures, the metrics table, then extra ``(heading, html)``
    sections."""
    body = []
    if run:
        body += ['<h2>Run</h2>', table_html(('', ''), run)]
    body.append('<h2>Figures</h2>')
    body += [figure_html(png, caption) for png, caption in figures]
    body.append('<h2>Metrics</h2>')
    body.append('<p class="small">Pairs are joint 1 / joint 2.</p>')
    body.append(table_html(('metric', 'value'), metric_rows(summary)))
    for heading, content in sections:
        body.append(f'<h2>{html.escape(heading)}</h2>{content}')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page(title, '\n'.join(body)))
    return path


# =============================================================== paper report
SMALL_ERROR_RAD = 0.01          # "a small neighbourhood of zero", our reading
PAPER_TORQUE_NM = (-5.0, 14.0)  # Sec. 4: "the control inputs are varying from -5Nm to 14Nm"
MASS_CHANGE_S = 20.0
WEIGHT_GROWTH = 0.5             # "not diverging": < 50 % growth from one window to the next


def _pair(values, digits: int) -> str:
    """'0.67 / 0.95': a joint-1 / joint-2 pair for a table cell."""
    return ' / '.join(f'{float(v):.{digits}f}' for v in values)


def _mrad(values_rad) -> str:
    return _pair([1e3 * float(v) for v in values_rad], 2)


def _range(lo: float, hi: float) -> str:
    return f'{float(lo):.1f} … {float(hi):.1f}'


def _final_window(traj, settle_s: float):
    import numpy as np
    t = traj.t_s
    end = float(t[-1]) if len(t) else 0.0
    start = end - 5.0 if end >= 10.0 else end * 0.75
    return t >= max(start, settle_s) - 1e-9 if len(t) else np.zeros(0, dtype=bool)


def _max_err(traj, mask) -> list[float]:
    import numpy as np
    e = np.abs(traj.position_rad - traj.reference_rad)[mask]
    return [float(v) for v in np.max(e, axis=0)] if len(e) else [float('nan')] * 2


def _window(traj, lo: float, hi: float):
    return (traj.t_s >= lo - 1e-9) & (traj.t_s < hi - 1e-9)


def _verdict(flags: list) -> bool | None:
    flags = [f for f in flags if f is not None]
    return None if not flags else all(flags)


def _runs(results: Mapping, scenarios=None, modes=None):
    """(scenario, mode, traj, summary) of the results that match."""
    for (scenario, mode), r in results.items():
        if (scenarios is None or scenario in scenarios) and (modes is None or mode in modes):
            yield scenario, mode, r['traj'], r['summary']


def _label(scenario: str, mode: str) -> str:
    return f'{law_label(mode)}, {scenario}'


# Each check yields rows (run, measured, met); met None: not evaluated.
def _bounded(results, settle_s, bound_rad, _periods):
    import numpy as np
    for scenario, mode, traj, s in _runs(results):
        finite = bool(np.all(np.isfinite(traj.position_rad)) and
                      np.all(np.isfinite(traj.torque_nm)) and
                      np.all(np.isfinite(traj.weight_norm[traj.t_s >= 0])))
        late_sat = int(np.sum(traj.saturated[traj.t_s >= 1.0 - 1e-9]))
        yield (_label(scenario, mode),
               f'max |q - q_d| for t >= {settle_s:g} s: '
               f'{_mrad(s["max_abs_error_rad"])} mrad (bound {1e3 * bound_rad:g}); '
               f'all signals finite: {fmt(finite)}; torque-limit '
               f'hits after 1 s: {late_sat}', bool(s.get('stable')) and finite)


def _converges(results, settle_s, _bound_rad, _periods):
    for scenario, mode, traj, _s in _runs(results, ('circle', 'mass_change')):
        final = _max_err(traj, _final_window(traj, settle_s))
        yield (_label(scenario, mode), f'max |q - q_d| in the final window: {_mrad(final)} mrad',
               all(e < SMALL_ERROR_RAD for e in final))


def _torque_range(results, _settle_s, _bound_rad, _periods):
    lo, hi = PAPER_TORQUE_NM
    for scenario, mode, _traj, s in _runs(results, ('circle',)):
        tmin, tmax = s['torque_min_nm'], s['torque_max_nm']
        yield (_label(scenario, mode),
               f'tau for t >= 1 s: joint 1 [{tmin[0]:.2f}, {tmax[0]:.2f}], joint 2 '
               f'[{tmin[1]:.2f}, {tmax[1]:.2f}] N m; {s["saturated_ticks"]} ticks clipped '
               f'at the limit in the first transient', bool(min(tmin) >= lo and max(tmax) <= hi))


def _torque_spread(result) -> float:
    s = result['summary']
    return max(b - a for a, b in zip(s['torque_min_nm'], s['torque_max_nm'], strict=True))


def _observer_inputs(results, _settle_s, _bound_rad, _periods):
    for scenario in ('circle', 'mass_change', 'step'):
        of, sf = results.get((scenario, 'output_feedback')), \
            results.get((scenario, 'state_feedback'))
        if of is None or sf is None:
            continue
        a, b = _torque_spread(of), _torque_spread(sf)
        yield (f'output vs state feedback, {scenario}',
               f'largest torque spread for t >= 1 s: output feedback {a:.2f} N m, state '
               f'feedback {b:.2f} N m', bool(a <= 1.1 * b))


def _mass_change(results, settle_s, bound_rad, _periods):
    for scenario, mode, traj, _s in _runs(results, ('mass_change',)):
        end = float(traj.t_s[-1])
        if end < MASS_CHANGE_S + 5.0:
            yield (_label(scenario, mode), f'not evaluated: the run ends at {end:.1f} s, '
                   f'the mass changes at {MASS_CHANGE_S:g} s', None)
            continue
        before = _max_err(traj, _window(traj, MASS_CHANGE_S - 1.0, MASS_CHANGE_S))
        after = _max_err(traj, _window(traj, MASS_CHANGE_S, MASS_CHANGE_S + 1.0))
        rest = _max_err(traj, traj.t_s >= MASS_CHANGE_S)
        final = _max_err(traj, _final_window(traj, settle_s))
        jump = max(a / b if b > 0 else float('inf') for a, b in zip(after, before, strict=True))
        yield (_label(scenario, mode),
               f'max error [19, 20) s {_mrad(before)}, [20, 21) s {_mrad(after)} mrad '
               f'(x{jump:.2f}); after 20 s {_mrad(rest)}; final window {_mrad(final)} mrad',
               bool(max(rest) < bound_rad and max(final) < SMALL_ERROR_RAD))


def _step(results, settle_s, _bound_rad, _periods):
    for scenario, mode, traj, s in _runs(results, ('step',)):
        final = _max_err(traj, _final_window(traj, settle_s))
        yield (_label(scenario, mode),
               f'max |q - q_d| in the final window {_mrad(final)} mrad; torque for t >= 1 s '
               f'{fmt(s["torque_min_nm"])}..{fmt(s["torque_max_nm"])} N m',
               bool(s.get('stable') and max(final) < SMALL_ERROR_RAD))


def _weights_bounded(results, _settle_s, _bound_rad, periods):
    import numpy as np
    for scenario, mode, traj, _s in _runs(results, None, ('state_feedback', 'output_feedback')):
        w, t = traj.weight_norm, traj.t_s
        end = float(t[-1])
        # one period of a periodic reference (the weights follow it), else 5 s
        span = periods.get(scenario) or 5.0
        if 2 * span > end:
            span = end / 4.0
        last = np.max(w[t >= end - span], axis=0)
        before = np.max(w[(t >= end - 2 * span) & (t < end - span)], axis=0)
        growth = float(np.max((last - before) / np.maximum(before, 1e-12)))
        finite = bool(np.all(np.isfinite(w)))
        yield (_label(scenario, mode),
               f'max ||W_i|| over the whole run {fmt(np.max(w, axis=0).tolist())}; last '
               f'{span:.3g} s {fmt(last.tolist())} vs the {span:.3g} s before '
               f'{fmt(before.tolist())} ({100 * growth:+.0f} %)',
               bool(finite and growth < WEIGHT_GROWTH))


def _claims(settle_s: float, bound_rad: float) -> list[tuple]:
    """(claim, where in the paper, our criterion, check) for each claim."""
    lo, hi = PAPER_TORQUE_NM
    return [
        ('The closed loop is bounded (uniform ultimate boundedness)', 'Theorems 1-2; Sec. 4',
         f'every signal finite, |q_i - q_di| < {bound_rad:g} rad for t >= {settle_s:g} s, '
         f'torque limit not hit after 1 s', _bounded),
        ('The tracking error converges to a small neighbourhood of zero',
         'Remark 5; Figs. 3-4, 7(b), 8-9, 12(b)',
         f'max |q_i - q_di| over the last 5 s (last quarter for runs under 10 s) below '
         f'{SMALL_ERROR_RAD:g} rad', _converges),
        (f'After the initial transient the control inputs stay within {lo:g}..{hi:g} N m',
         'Sec. 4, Fig. 6',
         f'min and max of tau_i over t >= 1 s inside [{lo:g}, {hi:g}] N m (circle scenario, '
         f'as Fig. 6)', _torque_range),
        ('The high-gain observer does not increase the control inputs',
         'Sec. 4 (discussion of Fig. 6)',
         'torque spread (max - min over t >= 1 s, worst joint) of output feedback at most '
         '10 % above that of state feedback', _observer_inputs),
        ('After the mass change at 20 s all three laws keep tracking and the error converges '
         'again', 'Sec. 4, Figs. 8-12',
         f'max |q_i - q_di| after 20 s below {bound_rad:g} rad and below {SMALL_ERROR_RAD:g} '
         f'rad in the final window (the size of the jump at 20 s is reported)', _mass_change),
        ('The step reference q_d = [0.14, 0.14] is tracked', 'Sec. 4, Figs. 13-15',
         f'stable, and max |q_i - q_di| below {SMALL_ERROR_RAD:g} rad in the final window',
         _step),
        ('The NN weight estimates stay bounded',
         'Figs. 7(a), 12(a); Remark 2 (sigma modification)',
         f'finite, and not diverging: the largest ||W_i|| over the last reference period (5 s '
         f'for the step; the last quarter of short runs) at most {100 * WEIGHT_GROWTH:.0f} % '
         f'above that over the period before', _weights_bounded),
    ]


def evaluate_claims(results: Mapping, settle_s: float, bound_rad: float,
                    periods: Mapping[str, float] | None = None) -> list[dict]:
    """Each of the paper's claims against our numbers: rows of (run, measured, met).

    ``results``: (scenario, mode) -> {'traj': Trajectory, 'summary': dict};
    ``periods``: scenario -> period of its reference [s] (None or absent: not periodic).
    """
    periods = dict(periods or {})
    claims = []
    for claim, source, criterion, check in _claims(settle_s, bound_rad):
        rows = list(check(results, settle_s, bound_rad, periods))
        claims.append({'claim': claim, 'source': source, 'criterion': criterion,
                       'rows': rows, 'met': _verdict([row[2] for row in rows])})
    return claims


# ------------------------------------------------- the claims against the baselines
# Each claim's measured quantity for one law (its runs only), lower is better; the claims
# about the network alone (the observer's inputs, the weights) have none.
NN_MODES = ('state_feedback', 'output_feedback')
SAME_WITHIN = 0.10     # "equal": within 10 % of the larger value


def _score_bounded(runs, settle_s):
    import numpy as np
    if not runs:
        return None
    worst = [max(r['summary']['max_abs_error_rad']) for r in runs.values()]
    stable = all(r['summary'].get('stable') for r in runs.values())
    return float(np.max(worst)) if stable else math.inf


def _score_final(scenarios):
    def score(runs, settle_s):
        chosen = [r for (sc, _m), r in runs.items() if sc in scenarios]
        if not chosen:
            return None
        return max(max(_max_err(r['traj'], _final_window(r['traj'], settle_s)))
                   if r['summary'].get('stable') else math.inf for r in chosen)
    return score


def _score_torque(runs, _settle_s):
    lo, hi = PAPER_TORQUE_NM
    chosen = [r['summary'] for (sc, _m), r in runs.items() if sc == 'circle']
    if not chosen:
        return None
    return max(max(0.0, lo - min(s['torque_min_nm']), max(s['torque_max_nm']) - hi)
               for s in chosen)


def _score_mass_change(runs, _settle_s):
    chosen = [r for (sc, _m), r in runs.items() if sc == 'mass_change']
    if not chosen or float(chosen[0]['traj'].t_s[-1]) < MASS_CHANGE_S + 5.0:
        return None
    return max(max(_max_err(r['traj'], r['traj'].t_s >= MASS_CHANGE_S)) for r in chosen)


# check -> (score, unit of the score, factor to that unit)
_SCORES = {_bounded: (_score_bounded, 'mrad', 1e3),
           _converges: (_score_final(('circle', 'mass_change')), 'mrad', 1e3),
           _torque_range: (_score_torque, 'N m outside the range', 1.0),
           _mass_change: (_score_mass_change, 'mrad', 1e3),
           _step: (_score_final(('step',)), 'mrad', 1e3)}


def _of_law(results: Mapping, mode: str) -> dict:
    return {key: r for key, r in results.items() if key[1] == mode}


def compare_with_baselines(results: Mapping, baselines: Mapping, settle_s: float
                           ) -> list[dict]:
    """Per claim: each NN law's measured quantity against the best baseline's (lower is
    better): 'better', 'equal' (within 10 %) or 'worse'; None where the claim is about
    the network alone or nothing was run.  ``baselines``: (scenario, law) -> run."""
    laws = list(dict.fromkeys(mode for _sc, mode in baselines))
    out = []
    for claim, _source, _criterion, check in _claims(settle_s, 0.0):
        entry = {'claim': claim, 'best_baseline': None, 'baseline_value': None,
                 'unit': None, 'nn': {}}
        out.append(entry)
        if check not in _SCORES or not laws:
            continue
        score, unit, factor = _SCORES[check]
        values = {law: score(_of_law(baselines, law), settle_s) for law in laws}
        values = {law: v for law, v in values.items() if v is not None}
        if not values:
            continue
        best = min(values, key=values.get)
        entry.update(best_baseline=best, baseline_value=factor * values[best], unit=unit)
        for mode in NN_MODES:
            mine = score(_of_law(results, mode), settle_s)
            if mine is None:
                continue
            b = values[best]
            if max(mine, b) == 0.0 or (math.isfinite(mine) and math.isfinite(b) and
                                       abs(mine - b) <= SAME_WITHIN * max(mine, b)):
                verdict = 'equal'
            else:
                verdict = 'better' if mine < b else 'worse'
            entry['nn'][mode] = {'value': factor * mine, 'verdict': verdict}
    return out


def _against_baselines_text(entry: dict) -> str:
    if entry['best_baseline'] is None:
        return 'n/a'
    def num(v):
        return 'unstable' if not math.isfinite(v) else f'{v:.3g}'
    parts = [f"{law_label(mode)}: {c['verdict']} ({num(c['value'])})"
             for mode, c in entry['nn'].items()]
    return (f"best baseline {law_label(entry['best_baseline'])} "
            f"{num(entry['baseline_value'])} {entry['unit']}; " + '; '.join(parts))


def assumptions(cfg, config_file: Path | None = None) -> list[tuple[str, str, str]]:
    """(what, our choice, where) for every place the paper is silent or inconsistent."""
    robot, plant, ctrl = cfg.robot, cfg.plant, cfg.controller
    safety = getattr(cfg, 'safety', None)
    limit = getattr(safety, 'torque_limit_nm', None)
    if limit is None:
        limit = getattr(ctrl, 'torque_limit_nm', None)
    limit_txt = fmt([float(v) for v in limit]) if limit is not None else 'see config'
    rows = [
        ('Distance l_ci to the centre of mass (missing from Table 1)',
         f'l_ci = {fmt([float(v) for v in robot.com_fraction])} x l_i, i.e. l_i / 2 '
         f'(uniform links, as the textbook two-link model with these constants)',
         'config/rehab.yaml robot.com_fraction; FIELD-NOTES'),
        ('Gravity g (not given)', f'{robot.gravity_mps2:g} m/s^2',
         'config/rehab.yaml robot.gravity_mps2'),
        ('Link-1 gravity term: (65)/(66) print l_c2',
         'l_c1, as the potential energy of link 1 and (64) imply', 'rehab_plant/dynamics.py'),
        ('Inertias after the mass change', 'I_i = 1/4 m_i l_i^2 recomputed from the new m_i',
         'config/rehab.yaml robot.inertia_coefficient'),
        ('User-force noise d(t): "N(0, 1)" but quoted as -0.783..0.818',
         f'one draw per 1 ms tick, the same draw in both components, held over the tick; '
         f'std {plant.user_force.noise_std_n:g} N (configurable), seed {plant.seed}',
         'rehab_config/user_force.py; config/rehab.yaml plant.user_force'),
        ('The 256 RBF centres "in [-1, 1]^8"',
         f'the 2^8 = 256 corners of {{-c, c}}^8 with c = {ctrl.nn.center_magnitude:g}, '
         f'eta^2 = {ctrl.nn.eta_squared:g}; every basis value near the operating point is '
         f'about e^-8, so the NN term is small (reported as nn_torque)',
         'config/rehab.yaml controller.nn; FIELD-NOTES'),
        ('Discretization of the high-gain observer (eps = 1e-3, poles -268 and -3732 rad/s)',
         f'{cfg.observer.discretization}: exact matrix-exponential discretization, position '
         f'held at the newest sample over the interval ending at it; forward Euler and RK4 '
         f'diverge at 1 kHz, and this is the only variant under which the paper\'s '
         f'output-feedback gains are stable in a 1 kHz loop',
         'rehab_observer/high_gain.py; config/rehab.yaml observer.discretization'),
        ('Sampling and control rate (not given)',
         f'{cfg.rate_hz:g} Hz; torque and user force held over each tick (zero-order hold); '
         f'RK4 with {plant.integrator_substeps} step(s) per tick; zero sensor-to-torque '
         f'latency (lockstep)', 'config/rehab.yaml loop, plant, run.latency_ms'),
        ('Torque limit and the initial transient',
         f'|tau_i| clipped at {limit_txt} N m: with q(0) = 0 and q_d(0) = [0, 0.14] the first '
         f'command under the paper\'s gains exceeds 200 N m; the paper\'s -5..14 N m range '
         f'describes the time after that transient, so torque ranges are taken over t >= 1 s '
         f'and the clipped ticks are counted', 'config/rehab.yaml safety; FIELD-NOTES'),
        ('What the model-based law (21) knows',
         f'model_based_knows_mass_change = {ctrl.model_based_knows_mass_change}: it uses the '
         f'true parameters, also after the mass change (ideal benchmark); the NN laws are '
         f'not told', 'config/rehab.yaml controller.model_based_knows_mass_change'),
        ('Integration of the weight update (25)/(43)',
         'explicit Euler at the loop period (fastest rate Gamma sigma = 0.2 1/s, far below '
         '1/dt)', 'rehab_controller/laws.py'),
        ('Robust term of (23)',
         f'"{ctrl.robust.term}" (as printed: -sgn(z2) (.) J^T f_bar, f_bar = '
         f'{fmt([float(v) for v in ctrl.robust.force_bound_n])} N), sign "{ctrl.robust.sign}";'
         f' the bounded form |J^T| f_bar is an option', 'config/rehab.yaml controller.robust'),
        ('Equation (71) (J^-1) has a typo', 'not used: only J^T enters the laws',
         'FIELD-NOTES'),
        ('Stability criterion of a run (the paper proves boundedness only)',
         f'every signal finite, max |q_i - q_di| < {cfg.run.stability_error_bound_rad:g} rad '
         f'for t >= settle_s, and no torque-limit hit after 1 s (a loop held only by the '
         f'limit is unstable)', 'rehab_analysis/summary.py; config/rehab.yaml run'),
        ('"Small neighbourhood of zero" and the claim checks',
         f'{SMALL_ERROR_RAD:g} rad over the last 5 s; torque range over t >= 1 s; weight '
         f'boundedness as less than {100 * WEIGHT_GROWTH:.0f} % growth of max ||W_i|| from '
         f'one reference period to the last (the paper shows 40 s only)',
         'rehab_analysis/report.py'),
    ]
    if config_file is not None and config_file.exists():
        for text in _config_assumptions(config_file):
            rows.append(('Config file note', text, config_file.name))
    return rows


def _config_assumptions(path: Path) -> list[str]:
    """The ``# ASSUMPTION:`` comments of a parameter file, with their continuation lines."""
    notes, current = [], None
    for line in path.read_text().splitlines():
        stripped = line.strip()
        if stripped.startswith('#') and 'ASSUMPTION' in stripped:
            current = stripped.lstrip('#').strip()
            current = current[current.index('ASSUMPTION'):]
            notes.append(current)
        elif current is not None and stripped.startswith('#'):
            notes[-1] += ' ' + stripped.lstrip('#').strip()
        else:
            current = None
    return notes


def write_paper_report(out: Path, results: Mapping, cfg, args,
                       extra_sections: Sequence[tuple[str, str]] = (),
                       baselines: Mapping | None = None) -> Path:
    """Figures per scenario (three laws overlaid), numbers, claims and assumptions;
    ``extra_sections`` ((heading, html), e.g. the seed study) follow the claims;
    ``baselines`` ((scenario, law) -> run) adds the NN laws against the best baseline
    per claim, and the baselines' rows to the numbers."""
    baselines = dict(baselines or {})
    from rehab_analysis.bench_record import code_commit
    from rehab_analysis.figures import caption, write_figures
    from rehab_config.schema import CONFIG_DIR

    out = Path(out)
    fig_dir = out / 'figures'
    settle = float(args.settle)
    bound = float(cfg.run.stability_error_bound_rad)
    network = (getattr(args, 'networks', None) or ['paper'])[0]
    body = [f'<p>Three control laws with the {html.escape(cfg.run.gains)} gains on three '
            f'scenarios, '
            f'{args.duration:g} s each, engine <b>{html.escape(args.engine)}</b>'
            + (' (the ROS 2 node graph in lockstep, every run recorded to a rosbag2 bag and '
               'the figures drawn from the bags)' if args.engine == 'graph' else
               ' (the closed loop in one process; the lockstep graph reproduces it bit for '
               'bit)') + f', seed {args.seed}, error metrics over t &ge; {settle:g} s, '
            f'network profile <b>{html.escape(network)}</b>'
            + (' (the paper\'s network)' if network == 'paper' else ' (ours, not the paper\'s)')
            + '; configuration <code>config/</code>'
            + ''.join(f' + <code>{html.escape(Path(f).name)}</code>'
                      for f in getattr(args, 'config', ()))
            + f', commit <code>{html.escape(code_commit())}'
            + '</code>.</p>']
    # --- claims first: the point of the report
    periods = {name: 2 * math.pi / sc.frequency_radps
               for name, sc in cfg.scenarios.items()
               if sc.reference == 'circle' and sc.frequency_radps > 0}
    claims = evaluate_claims(results, settle, bound, periods)
    against = compare_with_baselines(results, baselines, settle)
    for c, a in zip(claims, against, strict=True):
        c['against_baselines'] = a
    body.append('<h2>The paper\'s claims against our numbers</h2>')
    summary_rows_ = []
    classes = []
    for c in claims:
        verdict = {True: 'met', False: 'not met', None: 'not evaluated'}[c['met']]
        row = (c['claim'], c['source'], verdict)
        if baselines:
            row += (_against_baselines_text(c['against_baselines']),)
        summary_rows_.append(row)
        classes.append({True: 'met', False: 'notmet', None: 'na'}[c['met']])
    header = ('claim', 'paper', 'verdict') + (
        ('the NN laws against the best baseline (lower is better)',) if baselines else ())
    body.append(table_html(header, summary_rows_, classes))
    if baselines:
        body.append('<p class="small">Baselines: '
                    + ', '.join(html.escape(law_label(m))
                                for m in dict.fromkeys(m for _s, m in baselines))
                    + f'; each claim\'s quantity (the largest over its runs), equal within '
                    f'{100 * SAME_WITHIN:.0f} %; n/a: the claim is about the network alone '
                    f'or was not run.</p>')
    for c in claims:
        body.append(f'<h3>{html.escape(c["claim"])} <span class="small">'
                    f'({html.escape(c["source"])})</span></h3>')
        body.append(f'<p class="small">Criterion: {html.escape(c["criterion"])}</p>')
        rows = [(r[0], r[1], {True: 'met', False: 'not met', None: 'not evaluated'}[r[2]])
                for r in c['rows']]
        cls = [{True: 'met', False: 'notmet', None: 'na'}[r[2]] for r in c['rows']]
        body.append(table_html(('run', 'measured', 'verdict'), rows, cls))
    for heading, content in extra_sections:
        body.append(f'<h2>{html.escape(heading)}</h2>{content}')
    # --- numbers
    body.append('<h2>Our numbers</h2>')
    body.append(f'<p class="small">Joint 1 / joint 2. Errors |q - q_d| over t &ge; '
                f'{settle:g} s; the final window is the last 5 s; torques over t &ge; 1 s '
                f'(the first-millisecond transient is clipped at the torque limit and '
                f'counted).</p>')
    header = ['scenario', 'law', 'stable', 'rms error [mrad]', 'max error [mrad]',
              'final-window max [mrad]', 'τ₁ range [N m]', 'τ₂ range [N m]',
              'clipped ticks', '‖Ŵ‖ final', 'observer rms error [rad/s]']
    if args.engine == 'graph':
        header += ['real-time factor', 'bag = live summary', 'bag messages lost']
    rows = []
    for (scenario, mode), r in {**results, **baselines}.items():
        s, traj = r['summary'], r['traj']
        row = [scenario, law_label(mode), s['stable'], _mrad(s['rms_error_rad']),
               _mrad(s['max_abs_error_rad']),
               _mrad(_max_err(traj, _final_window(traj, settle))),
               _range(s['torque_min_nm'][0], s['torque_max_nm'][0]),
               _range(s['torque_min_nm'][1], s['torque_max_nm'][1]), s['saturated_ticks'],
               _pair(s['weight_norm_final'], 3),
               None if s['velocity_estimate_rms_error'] is None
               else _pair(s['velocity_estimate_rms_error'], 4)]
        if args.engine == 'graph':   # offline, a speed means nothing to the paper
            row += [s['real_time_factor'], r.get('bag_equals_live'), r.get('dropped')]
        rows.append(row)
    body.append(table_html(header, rows))
    # --- figures, three laws overlaid per scenario
    body.append('<h2>Figures</h2>')
    scenarios = []
    for scenario, _mode in results:
        if scenario not in scenarios:
            scenarios.append(scenario)
    for scenario in scenarios:
        runs = {mode: r['traj'] for (s, mode), r in results.items() if s == scenario}
        what = f'{scenario}, {args.duration:g} s, {cfg.run.gains} gains'
        paths = write_figures(runs, fig_dir, what, prefix=f'{scenario}_', scenario=scenario,
                              formats=getattr(args, 'formats', ('png',)))
        body.append(f'<h3>Scenario {html.escape(scenario)}</h3>')
        for path in paths:
            kind = path.stem[len(scenario) + 1:]
            body.append(figure_html(path, caption(kind, scenario, what.capitalize())))
    # --- assumptions
    body.append('<h2>Assumptions where the paper is silent</h2>')
    body.append(table_html(('what', 'our choice', 'where'),
                           assumptions(cfg, CONFIG_DIR / 'rehab.yaml')))
    body.append('<p class="small">Not checked: the paper\'s remark that larger adaptation '
                'gains Gamma_i reduce the error (one Gamma only, as in its tables).</p>')
    report = out / 'report.html'
    report.write_text(page('Reproduction of the paper\'s simulation study', '\n'.join(body)))
    (out / 'claims.json').write_text(json.dumps(
        [{k: v for k, v in c.items()} for c in claims], indent=2, default=str) + '\n')
    return report
