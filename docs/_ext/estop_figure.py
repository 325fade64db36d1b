"""The safety guide's figure (docs/guides/safety.md): an e-stop at 7 s, category 0 vs 1.

Drawn by the docs build (rehab_docs.write_generated) into
``docs/_generated/figures/estop_categories.png``, so it always shows the current code.
Offline closed loop (the same tick as the graph: rehab_closed_loop.loop), output
feedback, paper gains, circle, the paper's user force.  The e-stop is engaged at
t = 7 s; category 0 cuts the torque (the arm falls onto its end stop), category 1
(the default) brakes with tau = -D q' + G(q), captures the position and holds it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rehab_closed_loop.loop import ClosedLoop
from rehab_config.schema import load_config

ESTOP_S = 7.0


def run(category: int, estop_s: float, duration_s: float):
    cfg = load_config(overrides={'/**': {'run': {'duration_s': duration_s, 'settle_s': 1.0},
                                         'safety': {'stop': {'category': category}}}})
    loop = ClosedLoop(cfg)
    rows = []
    for k in range(cfg.ticks):
        if k == round(estop_s * cfg.rate_hz):
            loop.safety.engage_estop()
        rec = loop.tick()
        rows.append((rec.measurement.t_s, *rec.true_position_rad, *rec.true_velocity_radps,
                     *rec.result.torque_nm))
    return cfg, loop, np.array(rows)


def write_figure(path: Path, estop_s: float = ESTOP_S) -> Path:
    """Draw the figure into ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    duration = estop_s + 2.0
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    for col, category in enumerate((0, 1)):
        cfg, loop, r = run(category, estop_s, duration)
        t = r[:, 0]
        shown = t >= estop_s - 0.5
        stop = loop.safety.stop
        title = ('category 0: 0 N m at once (power cut)' if category == 0 else
                 'category 1: brake -D dq + G(q), then hold')
        for row, (sl, label, unit) in enumerate(((slice(1, 3), 'q', 'rad'),
                                                 (slice(3, 5), 'dq', 'rad/s'),
                                                 (slice(5, 7), 'tau', 'N m'))):
            ax = axes[row, col]
            for j in range(2):
                ax.plot(t[shown], r[shown, sl][:, j], label=f'{label}{j + 1}')
            ax.axvline(estop_s, color='red', linestyle='--', linewidth=1)
            if category == 1 and row == 0:
                ax.axvline(stop.rest_reached_s, color='green', linestyle=':', linewidth=1)
            if row == 0:
                lim = cfg.safety.position_limit_rad[0]
                ax.axhline(lim, color='grey', linewidth=0.5)
                ax.axhline(-lim, color='grey', linewidth=0.5)
                ax.axhline(cfg.plant.end_stops.lower_rad[0], color='black', linewidth=0.8)
                ax.set_title(title, fontsize=10)
            ax.set_ylabel(f'{label} [{unit}]')
            ax.grid(alpha=0.3)
            ax.legend(loc='upper right', fontsize=8)
        axes[2, col].set_xlabel('t [s]  (red: e-stop, green: at rest)')
    fig.suptitle(f'E-stop at {estop_s:g} s, output feedback, circle (offline loop); '
                 'grey: position limit, black: end stop', fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
