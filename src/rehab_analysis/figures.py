"""The paper's figures (Figs. 3-15: circle, mass change and step), fit for a paper.

Every function takes ``{law: Trajectory}`` so one run or the three laws overlaid
(as the paper draws them) use the same code.  Read at a glance, also in print:

* sized for a two-column paper (:data:`FIGURE_WIDTH_IN`, the full text width), with
  8-9 pt text at that size (:data:`PAPER_STYLE`), written as PNG, PDF or SVG;
* one colour and one line style per law in every panel (its ``style``), so the
  laws stay apart in grey print too;
* the reference (q_d, the desired velocity) as a wide light-grey line under the laws;
  the observer estimate in black dots, so it cannot be taken for the reference;
* the torques, and any other chattering signal (the sgn term of the state-feedback
  law), are drawn as their 20 ms mean over a light 20 ms min-max band, so no law
  hides another;
* no titles: what a figure shows, and the paper's figure it matches, is its caption
  (:func:`caption`), which the reports print under it;
* errors in mrad, torques in N m.

matplotlib runs headless (Agg).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rehab_analysis.summary import Trajectory  # noqa: E402
from rehab_config.registry import find, law_label, law_style  # noqa: E402

__all__ = ['FIGURES', 'FIGURE_NUMBERS', 'FIGURE_FORMATS',
           'PAPER_STYLE', 'write_figures', 'figure_number', 'caption', 'chatters']

REFERENCE_STYLE = {'color': '0.75', 'lw': 4.0, 'solid_capstyle': 'butt', 'zorder': 0}
ESTIMATE_STYLE = {'color': 'k', 'ls': (0, (1, 1.5)), 'lw': 1.1, 'zorder': 6}
FIGURE_FORMATS = ('png', 'pdf', 'svg')
FIGURE_WIDTH_IN = 7.16       # the text width of a two-column (IEEE) paper
PAPER_STYLE = {'font.size': 9, 'axes.labelsize': 9, 'axes.titlesize': 9,
               'legend.fontsize': 7.5, 'xtick.labelsize': 8, 'ytick.labelsize': 8,
               'lines.linewidth': 1.2, 'axes.grid': True, 'grid.alpha': 0.3,
               'legend.framealpha': 0.85, 'pdf.fonttype': 42, 'svg.fonttype': 'none'}
# The paper's figure of each kind, per scenario (Sec. 4: circle Figs. 3-7, mass change
# Figs. 8-12, step Figs. 13-15; the step has no velocity and no norm figure).
FIGURE_NUMBERS = {
    'circle': {'tracking': 'Figs. 3-4', 'velocity': 'Fig. 5', 'torque': 'Fig. 6',
               'norms': 'Fig. 7'},
    'mass_change': {'tracking': 'Figs. 8-9', 'velocity': 'Fig. 10', 'torque': 'Fig. 11',
                    'norms': 'Fig. 12'},
    'step': {'tracking': 'Figs. 13-14', 'torque': 'Fig. 15'},
}
# What each figure shows: the caption under it in the reports
FIGURE_CAPTIONS = {
    'tracking': 'Joint angles q against the reference q_d (wide grey), and the tracking '
                'error q - q_d [mrad]; the error axis is scaled to t >= 1 s',
    'velocity': 'Joint velocities against the desired velocity (wide grey); in output '
                'feedback the observer estimate in black dots (20 ms mean over its min-max '
                'band); the axis is scaled to t >= 1 s',
    'torque': 'Control inputs tau [N m] (20 ms mean over the min-max band); the axis is '
              'scaled to t >= 1 s',
    'norms': 'Norms of the NN weights ||W_i|| (solid: joint 1, dashed: joint 2) and of the '
             'tracking error ||z1||',
    'safety_timeline': 'q, dq and tau with the safety events of the run (dashed lines)',
}
NO_PAPER_FIGURE = 'no paper figure'
ENVELOPE_TICKS = 20      # a chattering signal is drawn as its min-max band over 20 ticks


def caption(kind: str, scenario: str | None = None, run: str = '') -> str:
    """The caption of figure ``kind``: what it shows, the run, the paper's figure."""
    number = figure_number(scenario, kind)
    paper = '' if not number else \
        ' No figure of the paper.' if number == NO_PAPER_FIGURE else f' Paper: {number}.'
    return f'{FIGURE_CAPTIONS.get(kind, kind)}.{f" {run}." if run else ""}{paper}'


# one colour and one line style per law in every panel of every figure: the law's own
# (ControlLaw.style; the paper's laws have Okabe-Ito colours, told apart by colour-blind
# readers, and dashes that tell them apart in grey print)
def _label(key: str) -> str:
    return law_label(key)


def _color(key: str, index: int = 0) -> str:
    return law_style(key)[0] or f'C{3 + index}'


def _style(key: str) -> object:
    return law_style(key)[1]


def figure_number(scenario: str | None, kind: str) -> str:
    """'Figs. 3-4' for the circle's tracking figure, NO_PAPER_FIGURE where the paper has
    none, '' without a scenario."""
    if scenario is None:
        return ''
    return FIGURE_NUMBERS.get(scenario, {}).get(kind, NO_PAPER_FIGURE)


def chatters(y, window: int = ENVELOPE_TICKS) -> bool:
    """True when a signal jumps from tick to tick: its mean one-tick change exceeds half
    of its mean change over ``window`` ticks (for a smooth signal the ratio is 1/window,
    for sign chatter or white noise about 1)."""
    y = np.asarray(y, dtype=float)
    y = y[np.isfinite(y)]
    if len(y) < 4 * window:
        return False
    step = float(np.mean(np.abs(np.diff(y))))
    span = float(np.mean(np.abs(y[window:] - y[:-window])))
    return step > 0 and step > 0.5 * span


def _envelope(t, y, window: int):
    """Min, mean and max of ``y`` over consecutive blocks of ``window`` samples."""
    n = len(y) // window * window
    blocks = np.asarray(y[:n], dtype=float).reshape(-1, window)
    return (np.asarray(t)[:n:window], blocks.min(axis=1), blocks.mean(axis=1),
            blocks.max(axis=1))


def _signal(ax, t, y, key: str, label: str, index: int = 0, banded: bool = False) -> None:
    """One law's signal in its colour.  A chattering (or, with ``banded``, any) signal is
    drawn as its 20 ms min-max band underneath and its 20 ms mean as a line, so no law
    hides another."""
    color, ls = _color(key, index), _style(key)
    if banded or chatters(y):
        tb, lo, mean, hi = _envelope(t, y, ENVELOPE_TICKS)
        ax.fill_between(tb, lo, hi, color=color, alpha=0.2, lw=0, zorder=1)
        ax.plot(tb, mean, color=color, ls=ls, zorder=3, label=label)
    else:
        ax.plot(t, y, color=color, ls=ls, zorder=2, label=label)


def _tracking(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(2, 2, figsize=(FIGURE_WIDTH_IN, 4.6), sharex=True)
    first = next(iter(runs.values()))
    for j in range(2):
        for i, (key, traj) in enumerate(runs.items()):
            _signal(axes[0, j], traj.t_s, traj.position_rad[:, j], key, _label(key), i)
            error_mrad = 1e3 * (traj.position_rad[:, j] - traj.reference_rad[:, j])
            _signal(axes[1, j], traj.t_s, error_mrad, key, _label(key), i)
        # q_d underneath, wide and light, so every law shows on it
        axes[0, j].plot(first.t_s, first.reference_rad[:, j], **REFERENCE_STYLE,
                        label='$q_d$')
        axes[0, j].set_ylabel(f'$q_{j + 1}$ [rad]')
        axes[1, j].set_ylabel(f'$q_{j + 1} - q_{{d{j + 1}}}$ [mrad]')
        axes[1, j].set_xlabel('t [s]')
        err = np.concatenate([1e3 * np.abs(t.position_rad[:, j] - t.reference_rad[:, j])
                              [t.t_s >= 1.0] for t in runs.values()])
        if len(err) and np.all(np.isfinite(err)):
            lim = max(1.5 * float(np.max(err)), 1e-4)
            axes[1, j].set_ylim(-lim, lim)   # the transient would hide the steady error
    axes[0, 0].legend()
    return fig


def _velocity(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 2.9), sharex=True)
    first = next(iter(runs.values()))
    for j in range(2):
        ax = axes[j]
        ax.plot(first.t_s, first.reference_velocity_radps[:, j], **REFERENCE_STYLE,
                label=r'$\dot q_d$')
        for i, (key, traj) in enumerate(runs.items()):
            _signal(ax, traj.t_s, traj.velocity_radps[:, j], key, _label(key), i,
                    banded=True)
            if np.any(np.isfinite(traj.velocity_estimate_radps[:, j])):
                # the estimate on top: black dots (20 ms mean) over a light band
                tb, lo, mean, hi = _envelope(traj.t_s, traj.velocity_estimate_radps[:, j],
                                             ENVELOPE_TICKS)
                ax.fill_between(tb, lo, hi, color='k', alpha=0.1, lw=0, zorder=4)
                ax.plot(tb, mean, **ESTIMATE_STYLE,
                        label=f'{_label(key)}: observer ' + r'$\hat x_2$')
        ax.set_xlabel('t [s]')
        ax.set_ylabel(rf'$\dot q_{j + 1}$ [rad/s]')
        v = np.concatenate([t.velocity_radps[:, j][t.t_s >= 1.0] for t in runs.values()])
        if len(v) and np.all(np.isfinite(v)):
            lim = max(1.5 * float(np.max(np.abs(v))), 0.05)
            ax.set_ylim(-lim, lim)
    axes[0].legend()
    return fig


def _torque(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 2.9), sharex=True)
    for j in range(2):
        for i, (key, traj) in enumerate(runs.items()):
            _signal(axes[j], traj.t_s, traj.torque_nm[:, j], key, _label(key), i,
                    banded=True)
        axes[j].set_xlabel('t [s]')
        axes[j].set_ylabel(rf'$\tau_{j + 1}$ [N m]')
        tau = np.concatenate([t.torque_nm[:, j][t.t_s >= 1.0] for t in runs.values()])
        if len(tau) and np.all(np.isfinite(tau)):
            lo, hi = float(np.min(tau)), float(np.max(tau))
            pad = 0.2 * max(hi - lo, 1.0)
            axes[j].set_ylim(lo - pad, hi + pad)
    axes[0].legend()
    return fig


def _norms(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 2.9), sharex=True)
    for i, (key, traj) in enumerate(runs.items()):
        spec = find(key)
        if spec is None or spec.adapts:
            for j, ls in ((0, '-'), (1, '--')):     # colour = law, line style = joint
                axes[0].plot(traj.t_s, traj.weight_norm[:, j], color=_color(key, i), ls=ls,
                             label=rf'{_label(key)}: $\|\hat W_{j + 1}\|$')
        z1_mrad = 1e3 * np.linalg.norm(traj.position_rad - traj.reference_rad, axis=1)
        axes[1].semilogy(traj.t_s, np.maximum(z1_mrad, 1e-9), color=_color(key, i),
                         ls=_style(key), label=_label(key))
    axes[0].set_ylabel(r'$\|\hat W_i\|$')
    axes[1].set_ylabel(r'$\|z_1\|$ [mrad]')
    for ax in axes:
        ax.set_xlabel('t [s]')
        ax.legend()
    return fig


FIGURES = {
    'tracking': _tracking,
    'velocity': _velocity,
    'torque': _torque,
    'norms': _norms,
}


def write_figures(runs: Mapping[str, Trajectory], out_dir: Path, title: str,
                  prefix: str = '', scenario: str | None = None,
                  formats: Sequence[str] = ('png',), dpi: int = 200) -> list[Path]:
    """Write each figure kind in every one of ``formats`` (``png``, ``pdf``, ``svg``);
    return the PNG paths, which the HTML reports embed (PNG is always written).

    ``title`` goes into the files' metadata, not onto the figure: what a figure shows is
    its caption (:func:`caption`).  ``dpi`` sets the resolution of the PNG.
    """
    unknown = [f for f in formats if f not in FIGURE_FORMATS]
    if unknown:
        raise ValueError(f'figure format {unknown[0]!r}: expected some of {FIGURE_FORMATS}')
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in FIGURES.items():
        with plt.rc_context(PAPER_STYLE):
            fig = draw(runs, title, scenario)
            fig.tight_layout()
            for fmt in dict.fromkeys(('png', *formats)):
                path = out_dir / f'{prefix}{name}.{fmt}'
                metadata = {'Title': title} if fmt in ('png', 'pdf', 'svg') else None
                fig.savefig(path, dpi=dpi, metadata=metadata)
                if fmt == 'png':
                    paths.append(path)
        plt.close(fig)
    return paths
