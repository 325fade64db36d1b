"""The seed study of the paper report: every law x scenario x network profile over N seeds.

``reproduce_paper.py --seeds N --networks paper,learning`` runs each (profile, scenario,
law) as one batch over the force-noise seeds and hands the results here:

* a table of rms error and torque range as mean +- 95 % interval over the seeds;
* the paper's claims judged on every seed (met in k of N);
* what the network does: its share of the torque, ||W|| over time, and whether the
  error after the mass change returns to within 1.2x its pre-change level;
* one figure per scenario with the error envelope over the seeds, profiles side by side.

The ``paper`` profile is the paper's network; every other profile is ours.
"""
from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rehab_analysis.stats import mean_ci95
from rehab_config.registry import find, law_label


def _adapts(mode: str) -> bool:
    """Whether law ``mode`` learns (has weights to show); unknown modes are shown."""
    spec = find(mode)
    return spec is None or spec.adapts

__all__ = ['SeedStudy', 'network_share', 'mass_change_levels', 'seed_study_html',
           'PAPER_NETWORK']

PAPER_NETWORK = 'paper'
RECOVERY_FACTOR = 1.2


def profile_title(network: str) -> str:
    if network == PAPER_NETWORK:
        return 'paper (the paper\'s network: 256 corner centres, eta^2 = 1)'
    return f'{network} (ours, not in the paper)'


def network_share(traj, start_s: float) -> list[float]:
    """mean |W^T S| / mean |tau| per joint over t >= start_s (0 for the model-based law)."""
    after = traj.t_s >= start_s - 1e-9
    nn = np.abs(np.nan_to_num(traj.nn_torque_nm[after])).mean(axis=0)
    tau = np.abs(traj.torque_nm[after]).mean(axis=0)
    return [float(a / b) if b > 0 else math.nan for a, b in zip(nn, tau, strict=True)]


def mass_change_levels(traj, change_s: float, period_s: float
                       ) -> tuple[float, float] | None:
    """(mean ||e|| over the period before the change, over the run's last period);
    None when the run is too short to hold both."""
    t = traj.t_s
    if t[-1] < change_s + period_s - 1e-9 or change_s - period_s < 0.0:
        return None
    e = np.linalg.norm(traj.position_rad - traj.reference_rad, axis=1)
    before = e[(t >= change_s - period_s - 1e-9) & (t < change_s - 1e-9)].mean()
    last = e[t >= t[-1] + (t[1] - t[0]) - period_s - 1e-9].mean()
    return float(before), float(last)


class SeedStudy:
    """What the report keeps of one batch (profile, scenario, law) over the seeds."""

    def __init__(self, network: str, scenario: str, mode: str, seeds: Sequence[int],
                 trajs: Sequence, summaries: Sequence[dict], settle_s: float,
                 mass_change: tuple[float, float] | None):
        self.network, self.scenario, self.mode = network, scenario, mode
        self.seeds = list(seeds)
        self.summaries = list(summaries)
        first = trajs[0]
        self.t_s = first.t_s[::10].copy()               # 100 Hz is plenty for a figure
        self.error_norm = np.array([
            np.linalg.norm(t.position_rad - t.reference_rad, axis=1)[::10] for t in trajs])
        self.weight_norm = first.weight_norm[::10].copy()   # seed `seeds[0]`
        self.share = np.array([network_share(t, settle_s) for t in trajs])
        self.recovery = None
        if mass_change is not None:
            levels = [mass_change_levels(t, *mass_change) for t in trajs]
            if all(v is not None for v in levels):
                self.recovery = np.array([last / before for before, last in levels])

    def stat(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        return mean_ci95([s[key] for s in self.summaries])

    @property
    def stable_count(self) -> int:
        return sum(bool(s['stable']) for s in self.summaries)


def _pm(mean, half, scale: float = 1.0, digits: int = 3) -> str:
    cells = []
    for m, h in zip(np.atleast_1d(mean), np.atleast_1d(half), strict=True):
        if not np.isfinite(m):
            cells.append('n/a')
        elif np.isfinite(h):
            cells.append(f'{m * scale:.{digits}g} &plusmn; {h * scale:.2g}')
        else:
            cells.append(f'{m * scale:.{digits}g}')
    return ', '.join(cells)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = ''.join(f'<th>{html.escape(h)}</th>' for h in header)
    body = ''.join('<tr>' + ''.join(f'<td>{c}</td>' for c in row) + '</tr>' for row in rows)
    return f'<table><tr>{head}</tr>{body}</table>'


def envelope_figure(studies: Mapping[tuple[str, str, str], SeedStudy], scenario: str,
                    networks: Sequence[str], path: Path, change_s: float | None) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(networks), figsize=(5.5 * len(networks), 4.2),
                             sharey=True, squeeze=False)
    for ax, network in zip(axes[0], networks, strict=True):
        for (net, sc, mode), st in studies.items():
            if net != network or sc != scenario:
                continue
            lo, hi = st.error_norm.min(axis=0), st.error_norm.max(axis=0)
            med = np.median(st.error_norm, axis=0)
            line, = ax.semilogy(st.t_s, med, lw=1, label=law_label(mode))
            ax.fill_between(st.t_s, np.maximum(lo, 1e-9), np.maximum(hi, 1e-9),
                            color=line.get_color(), alpha=0.25, lw=0)
        if change_s is not None:
            ax.axvline(change_s, color='k', ls=':', lw=1)
        n = len(next(iter(studies.values())).seeds)
        ax.set_title(f'{profile_title(network)}', fontsize=9)
        ax.set_xlabel('t [s]')
        ax.grid(alpha=0.3, which='both')
        ax.set_ylim(1e-7, 0.3)
    axes[0, 0].set_ylabel('||q - q_d|| [rad]')
    axes[0, 0].legend(fontsize=8, loc='upper right')
    fig.suptitle(f'{scenario}: tracking error over {n} force-noise seeds '
                 '(line: median, band: min..max)')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def weights_figure(studies: Mapping[tuple[str, str, str], SeedStudy], scenario: str,
                   networks: Sequence[str], path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    styles = {network: ls for network, ls in zip(networks, ('-', '--', ':', '-.'),
                                                 strict=False)}
    for (net, sc, mode), st in studies.items():
        if sc != scenario or not _adapts(mode) or net not in styles:
            continue
        for j in range(2):
            ax.semilogy(st.t_s, np.maximum(st.weight_norm[:, j], 1e-6), ls=styles[net],
                        lw=1, label=f'{net}: {law_label(mode)}, ||W_{j + 1}||')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('||W_i|| (seed of the first run)')
    ax.set_title(f'{scenario}: adaptive weights, profiles overlaid')
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def seed_study_html(studies: Mapping[tuple[str, str, str], SeedStudy],
                    claims: Mapping[str, list[dict]], networks: Sequence[str],
                    fig_dir: Path, mass_change: Mapping[str, tuple[float, float]],
                    figure_html) -> str:
    """The report section; ``claims[network]`` holds the per-claim seed counts."""
    first = next(iter(studies.values()))
    n = len(first.seeds)
    seeds = f'{first.seeds[0]}..{first.seeds[-1]}'
    out = [f'<p>Every law, scenario and network profile run over {n} force-noise seeds '
           f'({seeds}), each (profile, scenario, law) as one batch of the offline engine '
           '(rehab_closed_loop.batch; each run equals its single run within 1e-9 absolute '
           'in every logged value). '
           'Figures are mean &plusmn; half-width of the 95 % t-interval of the mean over the '
           'seeds. Profiles: '
           + '; '.join(f'<b>{html.escape(profile_title(p))}</b>' for p in networks)
           + '. The learning profile is our own design (docs/guides/learning-network.md); '
           'the paper\'s results are those of the <b>paper</b> profile.</p>']
    # claims over seeds
    out.append('<h3>The paper\'s claims over the seeds</h3>')
    names = [c['claim'] for c in claims[networks[0]]]
    rows = []
    for i, name in enumerate(names):
        row = [html.escape(name)]
        for p in networks:
            c = claims[p][i]
            verdict = ('met' if c['met'] == c['evaluated'] and c['evaluated'] else
                       'not evaluated' if not c['evaluated'] else 'not met')
            row.append(f'{verdict}: met in {c["met"]} of {c["evaluated"]} seeds')
        rows.append(row)
    out.append(_table(['claim', *[f'{p} profile' for p in networks]], rows))
    # numbers
    out.append('<h3>Error and torque over the seeds</h3>')
    rows = []
    for (net, sc, mode), st in studies.items():
        rms, rms_h = st.stat('rms_error_rad')
        mx, mx_h = st.stat('max_abs_error_rad')
        tmin, tmin_h = st.stat('torque_min_nm')
        tmax, tmax_h = st.stat('torque_max_nm')
        share, share_h = mean_ci95(st.share)
        rows.append([html.escape(net), html.escape(sc), law_label(mode),
                     f'{st.stable_count} / {n}', _pm(rms, rms_h, 1e3), _pm(mx, mx_h, 1e3),
                     _pm(tmin, tmin_h), _pm(tmax, tmax_h),
                     'n/a' if not _adapts(mode) else _pm(share, share_h, 100.0, 2)])
    out.append(_table(['profile', 'scenario', 'law', 'stable', 'rms |q - q_d| [mrad]',
                       'max |q - q_d| [mrad]', 'tau min (t >= 1 s) [N m]', 'tau max [N m]',
                       'NN share of |tau| [%]'], rows))
    # recovery after the mass change
    rec_rows = []
    for (net, sc, mode), st in studies.items():
        if st.recovery is None or not _adapts(mode):
            continue
        m, h = mean_ci95(st.recovery)
        ok = int(np.sum(st.recovery <= RECOVERY_FACTOR))
        rec_rows.append([html.escape(net), html.escape(sc), law_label(mode),
                         _pm(m, h), f'{ok} of {n}'])
    if rec_rows:
        out.append('<h3>Does the error come back after the mass change?</h3>')
        out.append('<p class="small">Mean ||e|| over the run\'s last reference period divided '
                   'by that over the period before the change; the paper claims the error '
                   f'converges again, we ask for at most {RECOVERY_FACTOR}x.</p>')
        out.append(_table(['profile', 'scenario', 'law', 'last period / period before',
                           f'seeds within {RECOVERY_FACTOR}x'], rec_rows))
    # figures
    out.append('<h3>Error envelopes and weights</h3>')
    scenarios = []
    for _, sc, _ in studies:
        if sc not in scenarios:
            scenarios.append(sc)
    for sc in scenarios:
        change = mass_change.get(sc)
        path = envelope_figure(studies, sc, networks, fig_dir / f'seeds_{sc}_envelope.png',
                               None if change is None else change[0])
        out.append(figure_html(path, f'{sc}: ||q - q_d|| over {n} seeds (median and '
                                     'min..max band), profiles side by side.'))
        path = weights_figure(studies, sc, networks, fig_dir / f'seeds_{sc}_weights.png')
        out.append(figure_html(path, f'{sc}: ||W_1||, ||W_2|| over time for each profile.'))
    return '\n'.join(out)
