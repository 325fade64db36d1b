"""The paper's figures (Figs. 3-7, and their mass-change and step versions) as PNGs.

Every function takes ``{label: Trajectory}`` so one run or the three laws overlaid
(as the paper draws them) use the same code.  matplotlib runs headless (Agg).
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rehab_analysis.summary import Trajectory  # noqa: E402

__all__ = ['FIGURES', 'write_figures']

LABELS = {'model_based': 'model-based (21)', 'state_feedback': 'NN state feedback (23)',
          'output_feedback': 'NN output feedback (42)'}


def _label(key: str) -> str:
    return LABELS.get(key, key)


def _tracking(runs: Mapping[str, Trajectory], title: str):
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    first = next(iter(runs.values()))
    for j in range(2):
        axes[0, j].plot(first.t_s, first.reference_rad[:, j], 'k--', lw=1.2, label='$q_d$')
        for key, traj in runs.items():
            axes[0, j].plot(traj.t_s, traj.position_rad[:, j], lw=1, label=_label(key))
            axes[1, j].plot(traj.t_s, traj.position_rad[:, j] - traj.reference_rad[:, j],
                            lw=1, label=_label(key))
        axes[0, j].set_ylabel(f'$q_{j + 1}$ [rad]')
        axes[1, j].set_ylabel(f'$q_{j + 1} - q_{{d{j + 1}}}$ [rad]')
        axes[1, j].set_xlabel('t [s]')
        err = np.concatenate([np.abs(t.position_rad[:, j] - t.reference_rad[:, j])[t.t_s >= 1.0]
                              for t in runs.values()])
        if len(err) and np.all(np.isfinite(err)):
            lim = max(1.5 * float(np.max(err)), 1e-4)
            axes[1, j].set_ylim(-lim, lim)   # the transient would hide the steady error
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f'{title}: tracking and error (Figs. 3-4); error axis clipped after 1 s')
    return fig


def _velocity(runs: Mapping[str, Trajectory], title: str):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    first = next(iter(runs.values()))
    for j in range(2):
        ax = axes[j]
        ax.plot(first.t_s, first.reference_velocity_radps[:, j], 'k--', lw=1.2,
                label=r'$\dot q_d$')
        for key, traj in runs.items():
            ax.plot(traj.t_s, traj.velocity_radps[:, j], lw=1, label=f'{_label(key)}')
            if np.any(np.isfinite(traj.velocity_estimate_radps[:, j])):
                ax.plot(traj.t_s, traj.velocity_estimate_radps[:, j], ':', lw=1,
                        label=f'{_label(key)}: observer ' + r'$\hat x_2$')
        ax.set_xlabel('t [s]')
        ax.set_ylabel(rf'$\dot q_{j + 1}$ [rad/s]')
        v = np.concatenate([t.velocity_radps[:, j][t.t_s >= 1.0] for t in runs.values()])
        if len(v) and np.all(np.isfinite(v)):
            lim = max(1.5 * float(np.max(np.abs(v))), 0.05)
            ax.set_ylim(-lim, lim)
    axes[0].legend(fontsize=7)
    fig.suptitle(f'{title}: joint velocities (Fig. 5); axis clipped after 1 s')
    return fig


def _torque(runs: Mapping[str, Trajectory], title: str):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for j in range(2):
        for key, traj in runs.items():
            axes[j].plot(traj.t_s, traj.torque_nm[:, j], lw=0.8, label=_label(key))
        axes[j].set_xlabel('t [s]')
        axes[j].set_ylabel(rf'$\tau_{j + 1}$ [N m]')
        tau = np.concatenate([t.torque_nm[:, j][t.t_s >= 1.0] for t in runs.values()])
        if len(tau) and np.all(np.isfinite(tau)):
            lo, hi = float(np.min(tau)), float(np.max(tau))
            pad = 0.2 * max(hi - lo, 1.0)
            axes[j].set_ylim(lo - pad, hi + pad)
    axes[0].legend(fontsize=8)
    fig.suptitle(f'{title}: control inputs (Fig. 6); axis shows t >= 1 s range '
                 '(the first-ms transient is off scale)')
    return fig


def _norms(runs: Mapping[str, Trajectory], title: str):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for key, traj in runs.items():
        if key != 'model_based':
            for j in range(2):
                axes[0].plot(traj.t_s, traj.weight_norm[:, j], lw=1,
                             label=rf'{_label(key)}: $\|\hat W_{j + 1}\|$')
        z1 = np.linalg.norm(traj.position_rad - traj.reference_rad, axis=1)
        axes[1].semilogy(traj.t_s, np.maximum(z1, 1e-12), lw=1, label=_label(key))
    axes[0].set_ylabel(r'$\|\hat W_i\|$')
    axes[1].set_ylabel(r'$\|z_1\|$ [rad]')
    for ax in axes:
        ax.set_xlabel('t [s]')
        ax.legend(fontsize=7)
    fig.suptitle(f'{title}: weight norms and error norm (Fig. 7)')
    return fig


FIGURES = {
    'tracking': _tracking,
    'velocity': _velocity,
    'torque': _torque,
    'norms': _norms,
}


def write_figures(runs: Mapping[str, Trajectory], out_dir: Path, title: str,
                  prefix: str = '') -> list[Path]:
    """Write one PNG per figure kind; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in FIGURES.items():
        fig = draw(runs, title)
        fig.tight_layout()
        path = out_dir / f'{prefix}{name}.png'
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths
