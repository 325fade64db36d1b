"""The paper's figures (Figs. 3-15: circle, mass change and step) as PNGs.

Every function takes ``{law: Trajectory}`` so one run or the three laws overlaid
(as the paper draws them) use the same code.  Read at a glance:

* the title names the paper's figure for the scenario (:data:`FIGURE_NUMBERS`);
* one colour per law in every panel (:data:`LAW_COLORS`);
* the torques, and any other chattering signal (the sgn term of the state-feedback
  law), are drawn as their 20 ms mean over a light 20 ms min-max band, so no law
  hides another;
* q_d and the observer estimate are drawn on top, in black;
* errors in mrad, torques in N m.

matplotlib runs headless (Agg).
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rehab_analysis.summary import LAW_NAMES, Trajectory  # noqa: E402

__all__ = ['FIGURES', 'FIGURE_NUMBERS', 'LAW_COLORS', 'write_figures', 'figure_number',
           'chatters']

# one colour per law in every panel of every figure
LAW_COLORS = {'model_based': 'tab:blue', 'state_feedback': 'tab:orange',
              'output_feedback': 'tab:green'}
# The paper's figure of each kind, per scenario (Sec. 4: circle Figs. 3-7, mass change
# Figs. 8-12, step Figs. 13-15; the step has no velocity and no norm figure).
FIGURE_NUMBERS = {
    'circle': {'tracking': 'Figs. 3-4', 'velocity': 'Fig. 5', 'torque': 'Fig. 6',
               'norms': 'Fig. 7'},
    'mass_change': {'tracking': 'Figs. 8-9', 'velocity': 'Fig. 10', 'torque': 'Fig. 11',
                    'norms': 'Fig. 12'},
    'step': {'tracking': 'Figs. 13-14', 'torque': 'Fig. 15'},
}
NO_PAPER_FIGURE = 'no paper figure'
ENVELOPE_TICKS = 20      # a chattering signal is drawn as its min-max band over 20 ticks


def _label(key: str) -> str:
    return LAW_NAMES.get(key, key)


def _color(key: str, index: int = 0) -> str:
    return LAW_COLORS.get(key, f'C{3 + index}')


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
    color = _color(key, index)
    if banded or chatters(y):
        tb, lo, mean, hi = _envelope(t, y, ENVELOPE_TICKS)
        ax.fill_between(tb, lo, hi, color=color, alpha=0.25, lw=0, zorder=1)
        ax.plot(tb, mean, color=color, lw=1.1, zorder=3,
                label=f'{label} ({ENVELOPE_TICKS} ms mean; band: min-max)')
    else:
        ax.plot(t, y, color=color, lw=1.0, alpha=0.85, zorder=2, label=label)


def _title(fig, title: str, what: str, scenario: str | None, kind: str,
           note: str = '') -> None:
    number = figure_number(scenario, kind)
    paper = '' if not number else \
        ' (no paper figure)' if number == NO_PAPER_FIGURE else f' (paper {number})'
    fig.suptitle(f'{title}: {what}{paper}{note}')


def _tracking(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    first = next(iter(runs.values()))
    for j in range(2):
        for i, (key, traj) in enumerate(runs.items()):
            _signal(axes[0, j], traj.t_s, traj.position_rad[:, j], key, _label(key), i)
            error_mrad = 1e3 * (traj.position_rad[:, j] - traj.reference_rad[:, j])
            _signal(axes[1, j], traj.t_s, error_mrad, key, _label(key), i)
        # q_d on top, black and dashed, so the laws underneath cannot hide it
        axes[0, j].plot(first.t_s, first.reference_rad[:, j], color='k', ls=(0, (5, 3)),
                        lw=1.3, zorder=5, label='$q_d$')
        axes[0, j].set_ylabel(f'$q_{j + 1}$ [rad]')
        axes[1, j].set_ylabel(f'$q_{j + 1} - q_{{d{j + 1}}}$ [mrad]')
        axes[1, j].set_xlabel('t [s]')
        err = np.concatenate([1e3 * np.abs(t.position_rad[:, j] - t.reference_rad[:, j])
                              [t.t_s >= 1.0] for t in runs.values()])
        if len(err) and np.all(np.isfinite(err)):
            lim = max(1.5 * float(np.max(err)), 1e-4)
            axes[1, j].set_ylim(-lim, lim)   # the transient would hide the steady error
    axes[0, 0].legend(fontsize=8)
    _title(fig, title, 'tracking and error', scenario, 'tracking',
           '; error axis clipped after 1 s')
    return fig


def _velocity(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    first = next(iter(runs.values()))
    for j in range(2):
        ax = axes[j]
        for i, (key, traj) in enumerate(runs.items()):
            _signal(ax, traj.t_s, traj.velocity_radps[:, j], key, _label(key), i,
                    banded=True)
            if np.any(np.isfinite(traj.velocity_estimate_radps[:, j])):
                # the estimate on top: black, dotted 20 ms mean over a grey band
                tb, lo, mean, hi = _envelope(traj.t_s, traj.velocity_estimate_radps[:, j],
                                             ENVELOPE_TICKS)
                ax.fill_between(tb, lo, hi, color='k', alpha=0.12, lw=0, zorder=4)
                ax.plot(tb, mean, color='k', ls=(0, (1, 1.2)), lw=1.3, zorder=6,
                        label=f'{_label(key)}: observer ' + r'$\hat x_2$'
                        + f' ({ENVELOPE_TICKS} ms mean; band: min-max)')
        ax.plot(first.t_s, first.reference_velocity_radps[:, j], color='0.45',
                ls=(0, (5, 3)), lw=1.3, zorder=5, label=r'$\dot q_d$')
        ax.set_xlabel('t [s]')
        ax.set_ylabel(rf'$\dot q_{j + 1}$ [rad/s]')
        v = np.concatenate([t.velocity_radps[:, j][t.t_s >= 1.0] for t in runs.values()])
        if len(v) and np.all(np.isfinite(v)):
            lim = max(1.5 * float(np.max(np.abs(v))), 0.05)
            ax.set_ylim(-lim, lim)
    axes[0].legend(fontsize=7)
    _title(fig, title, 'joint velocities', scenario, 'velocity', '; axis clipped after 1 s')
    return fig


def _torque(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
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
    axes[0].legend(fontsize=8)
    _title(fig, title, 'control inputs', scenario, 'torque',
           '; axis: range after 1 s')
    return fig


def _norms(runs: Mapping[str, Trajectory], title: str, scenario: str | None = None):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for i, (key, traj) in enumerate(runs.items()):
        if key != 'model_based':
            for j, ls in ((0, '-'), (1, '--')):     # colour = law, line style = joint
                axes[0].plot(traj.t_s, traj.weight_norm[:, j], color=_color(key, i), ls=ls,
                             lw=1, label=rf'{_label(key)}: $\|\hat W_{j + 1}\|$')
        z1_mrad = 1e3 * np.linalg.norm(traj.position_rad - traj.reference_rad, axis=1)
        axes[1].semilogy(traj.t_s, np.maximum(z1_mrad, 1e-9), color=_color(key, i), lw=1,
                         label=_label(key))
    axes[0].set_ylabel(r'$\|\hat W_i\|$')
    axes[1].set_ylabel(r'$\|z_1\|$ [mrad]')
    for ax in axes:
        ax.set_xlabel('t [s]')
        ax.legend(fontsize=7)
    _title(fig, title, 'weight norms and error norm', scenario, 'norms')
    return fig


FIGURES = {
    'tracking': _tracking,
    'velocity': _velocity,
    'torque': _torque,
    'norms': _norms,
}


def write_figures(runs: Mapping[str, Trajectory], out_dir: Path, title: str,
                  prefix: str = '', scenario: str | None = None) -> list[Path]:
    """Write one PNG per figure kind; return their paths.  With ``scenario`` the titles
    name the paper's figure for that scenario."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in FIGURES.items():
        fig = draw(runs, title, scenario)
        fig.tight_layout()
        path = out_dir / f'{prefix}{name}.png'
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths
