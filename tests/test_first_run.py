"""What a first run shows: the summary, the progress line, figures, the report, and the
command lines' named refusals."""
from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from rehab_analysis.figures import (
    ESTIMATE_STYLE,
    FIGURES,
    PAPER_STYLE,
    REFERENCE_STYLE,
    caption,
    write_figures,
)
from rehab_analysis.report import run_rows, write_run_report
from rehab_analysis.summary import format_summary_table
from rehab_bringup.progress import TickProgress, progress_text
from rehab_closed_loop.loop import ClosedLoop
from rehab_config.errors import ConfigError
from rehab_config.registry import known_laws
from rehab_config.schema import DEFAULT_CONFIG_FILES, MODES, build_config, load_config, load_tree

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ the summary
def test_summary_table_is_rounded_and_leaves_out_fields_without_a_value():
    table = format_summary_table({
        'duration_s': 1.0150000000000001,
        'real_time_factor': None,                                  # sim clock: none
        'timing': {'period_ms': {'p50': None, 'p99': None, 'max': None},
                   'latency_ms': {'p50': 0.812345678, 'p99': None},
                   'deadline_misses': 0},
        'safety': {'watchdog_trips': {'controller_measurement': 0, 'plant_command': 1},
                   'rejected': {}},
        'rms_error_rad': [0.000661076103875, 0.000983269255268932],
    })
    assert table.splitlines() == [
        '  duration_s              1.015',
        '  timing.latency_ms       p50 0.8123',
        '  timing.deadline_misses  0',
        '  safety.watchdog_trips   controller_measurement 0, plant_command 1',
        '  safety.rejected         none',
        '  rms_error_rad           [0.0006611, 0.0009833]',
    ]


# ------------------------------------------------------------------ the progress line
def test_progress_line_has_a_bar_of_the_known_length():
    assert progress_text(10.0, 40.0, 1.234, 8.8e-4) == (
        '[######------------------]  25.0 %  t =  10.00 / 40.0 s  RTF  1.23x  '
        '|z1| 8.8e-04 rad')
    assert progress_text(40.0, 40.0).startswith('[' + '#' * 24 + '] 100.0 %')
    assert progress_text(0.0, 40.0).startswith('[' + '-' * 24 + ']   0.0 %')
    assert 'RTF   --' in progress_text(1.0, 40.0)           # no rate yet


def test_graph_progress_line_is_new_only_when_the_tick_changes():
    progress = TickProgress(dt_s=0.001, total_ticks=40000)
    first = progress.line(400, now_s=9.0)
    assert first is not None and 'RTF   --' in first        # the first tick: no rate yet
    assert progress.line(400, now_s=9.5) is None            # same tick: nothing to show
    second = progress.line(1400, now_s=10.0, error_rad=1e-3)
    assert second is not None and ' 1.40 / 40.0 s' in second and 'RTF  1.00x' in second
    assert progress.line(1400, now_s=10.6, error_rad=2e-3) is None


# ------------------------------------------------------------------ config errors
def _tree_with(change) -> dict:
    tree = copy.deepcopy(load_tree(DEFAULT_CONFIG_FILES))
    change(tree)
    return tree


@pytest.mark.parametrize('change, message', [
    (lambda t: t['/**']['safety'].__setitem__('torque_limit', [1.0, 1.0]),
     'safety.torque_limit: unknown key (did you mean `torque_limit_nm`?)'),
    (lambda t: t['/**']['safety']['stop'].__setitem__('categroy', 1),
     'safety.stop.categroy: unknown key (did you mean `category`?)'),
    (lambda t: t['controller']['nn']['learning'].__setitem__('gama', [1.0, 1.0]),
     'controller.nn.learning.gama: unknown key (did you mean `gamma`?)'),
    (lambda t: t['/**']['scenarios']['circle'].__setitem__('amplitude', [0.1, 0.1]),
     'scenarios.circle.amplitude: unknown key (did you mean `amplitude_rad`?)'),
    (lambda t: t.__setitem__('controler', {}),
     'controler: unknown node name (did you mean `controller`?)'),
    (lambda t: t['/**'].__setitem__('zzz', 1), 'zzz: unknown key'),     # nothing close
])
def test_an_unknown_key_names_the_nearest_known_one(change, message):
    with pytest.raises(ConfigError) as err:
        build_config(_tree_with(change))
    assert str(err.value).startswith(message)
    if 'did you mean' not in message:
        assert 'did you mean' not in str(err.value)


# ------------------------------------------------------------------ command lines
def test_simulate_refuses_zero_workers():
    out = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'simulate.py'), '--seeds',
                          '2', '--workers', '0', '--duration', '0.1'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert '--workers: expected at least 1 process, got 0' in out.stderr


def test_reproduce_paper_runs_offline_by_default_and_its_help_says_how_long():
    out = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'reproduce_paper.py'),
                          '--help'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    help_text = ' '.join(out.stdout.split())
    assert ('offline (default): the closed loop in this process, about a minute of CPU for '
            'the 18 runs' in help_text)
    assert 'several minutes for each nine 40 s runs' in help_text
    code = ('import sys; sys.path.insert(0, "scripts"); import reproduce_paper as r; '
            'print(r.build_parser().parse_args([]).engine)')
    engine = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert engine.stdout.strip() == 'offline', engine.stderr


# ------------------------------------------------------------------ figures and report
@pytest.fixture(scope='module')
def runs():
    out = {}
    for mode in MODES:
        cfg = load_config(overrides={'/**': {'run': {'mode': mode, 'duration_s': 0.3,
                                                     'settle_s': 0.1}}})
        out[mode] = ClosedLoop(cfg).run()[0]
    return out


@pytest.mark.slow            # every figure in three formats
def test_figures_in_every_format_at_the_chosen_resolution(tmp_path, runs):
    paths = write_figures(runs, tmp_path, 'three laws', scenario='circle',
                          formats=('pdf', 'svg'), dpi=120)
    assert [p.name for p in paths] == [f'{kind}.png' for kind in FIGURES]
    for kind in FIGURES:
        for fmt in ('png', 'pdf', 'svg'):
            assert (tmp_path / f'{kind}.{fmt}').stat().st_size > 1000
    assert (tmp_path / 'tracking.pdf').read_bytes().startswith(b'%PDF')
    width_px = int.from_bytes((tmp_path / 'torque.png').read_bytes()[16:20], 'big')
    assert width_px == pytest.approx(7.16 * 120, abs=2)     # the paper's text width
    with pytest.raises(ValueError, match="figure format 'jpg'"):
        write_figures(runs, tmp_path, 'x', formats=('jpg',))


def _draw(kind, runs):
    with plt.rc_context(PAPER_STYLE):
        fig = FIGURES[kind](runs, 'three laws', 'circle')
    return fig


def test_each_law_has_its_own_colour_and_line_style_and_no_figure_has_a_title(runs):
    laws = [known_laws()[mode].style for mode in MODES]
    assert len({(c, str(ls)) for c, ls in laws}) == len({c for c, _ in laws}) == len(MODES)
    for kind in FIGURES:
        fig = _draw(kind, runs)
        try:
            assert fig._suptitle is None                 # what it shows is the caption
            assert all(not ax.get_title() for ax in fig.axes)
            texts = [t.get_text() for ax in fig.axes if ax.get_legend()
                     for t in ax.get_legend().get_texts()]
            assert all(t.get_fontsize() >= 7.5 for ax in fig.axes if ax.get_legend()
                       for t in ax.get_legend().get_texts()), kind
            assert all(label.get_fontsize() >= 8 for ax in fig.axes
                       for label in ax.get_xticklabels()), kind
            if kind != 'norms':
                lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
                drawn = {(line.get_color(), str(line.get_linestyle())) for name, line
                         in lines.items() if name in texts and 'observer' not in name
                         and name not in ('$q_d$', r'$\dot q_d$')}
                assert len(drawn) == len(MODES), (kind, drawn)
        finally:
            plt.close(fig)


def test_velocity_figure_tells_the_desired_velocity_from_the_observer_estimate(runs):
    fig = _draw('velocity', runs)
    try:
        lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
        desired = lines[r'$\dot q_d$']
        estimate = next(line for name, line in lines.items() if 'observer' in name)
        assert desired.get_color() != estimate.get_color()
        assert desired.get_linewidth() >= 2 * estimate.get_linewidth()
        assert desired.get_linewidth() == REFERENCE_STYLE['lw']
        assert estimate.get_linewidth() == ESTIMATE_STYLE['lw']
        assert not np.allclose(desired.get_ydata()[:10], estimate.get_ydata()[:10])
    finally:
        plt.close(fig)


def test_captions_say_what_a_figure_shows_and_which_paper_figure_it_is():
    assert caption('tracking', 'circle', 'Output feedback, circle') == (
        'Joint angles q against the reference q_d (wide grey), and the tracking error '
        'q - q_d [mrad]; the error axis is scaled to t >= 1 s. Output feedback, circle. '
        'Paper: Figs. 3-4.')
    assert caption('velocity', 'step').endswith('No figure of the paper.')


def test_run_report_names_configuration_gains_seed_and_commit(tmp_path):
    cfg = load_config(overrides={'/**': {'run': {'gains': 'deployment'}},
                                 'plant': {'seed': 7}})
    rows = dict(run_rows(cfg, 'config/ and my.yaml', 'abc1234'))
    k1, k2 = cfg.gain_set.k1, cfg.gain_set.k2
    assert rows['configuration'] == 'config/ and my.yaml'
    assert rows['gains'] == (f'deployment: K1 = diag({k1[0]:g}, {k1[1]:g}), '
                             f'K2 = diag({k2[0]:g}, {k2[1]:g})')
    assert rows['seed'] == '7' and rows['commit'] == 'abc1234'
    summary = {'mode': 'output_feedback', 'stable': True}
    page = write_run_report(tmp_path / 'report.html', 'run', summary, [],
                            run=list(rows.items())).read_text()
    for value in ('config/ and my.yaml', 'deployment: K1 = diag(', '>7<', 'abc1234'):
        assert value in page, value
