"""Every example in the docs runs: each ``bash`` command and YAML block of README.md and
docs/guides/*.md, and each command in a table of theirs, run as a user would run it.

The commands are extracted from the pages (never listed here), so an example changed
or added on any page is run by the next test run.  Each page runs in a scratch
directory of its own, which holds links to the repository's scripts, sources, config
and venv (so ``results/...`` lands there), in the page's order; commands under
``# terminal N`` comments run at the same time, as their terminals would.  Long runs
are cut short (``CUTS``: a shorter ``--duration``, fewer seeds or points).  A YAML
block is a sweep spec (``axes:``: the sweep must accept and run it) or a parameter
file (``ros__parameters``: validated; written to the file its first line names, for
the page's commands).  The few commands that cannot run here are in ``SKIP``, each
with its reason.
"""
from __future__ import annotations

import re
import shlex
import socket
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from graphutil import graph_env, new_domain_id

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
PAGES = [README, *sorted((ROOT / 'docs' / 'guides').glob('*.md'))]
# what a page's scratch directory links to, so its relative paths work as in a checkout
LINKED = ('scripts', 'src', 'config', 'examples', 'bench', 'docs', '.venv', 'Makefile',
          'pyproject.toml', 'tests')

# command (its start, after `python `; with a trailing $ the whole command) -> why it
# does not run here
SKIP = {
    'make demo': 'a 40 s graph run and its report; its two steps (bringup.py --record, '
                 'analyze.py) run cut short on the recording page',
    'make test': 'the whole test suite, this test included',
    'scripts/bringup.py --plant external --clock wall$': 'waits for a robot\'s driver; the '
                 'walk-through (two terminals) runs it against one',
    'PYTHONPATH=examples ARM_PORT=/dev/ttyUSB0': 'needs your serial arm on ARM_PORT; '
                 'tests/test_backend_graph.py runs the same backend against a made-up '
                 'device on a pseudo-terminal',
    'scripts/estop.py': 'talks to a running graph; tests/test_console_graph.py runs '
                        'engage, reset and status against one',
    'sudo ip link set can0': 'a real CAN interface (socketcan); there is no vcan here',
    'candump can0': 'a real CAN interface (can-utils)',
    '.venv/bin/python -m rehab_canopen.emulator': 'the emulated drives serve until '
                 'stopped; bringup.py --plant canopen --emulate starts them '
                 '(tests/test_canopen_graph.py)',
    'bench/soak.py': 'an hour of the wall-clock graph; tests/test_soak.py runs its '
                     '2-minute version',
    'dask scheduler': 'a cluster across machines: a server that runs until stopped',
    'dask worker': 'a cluster across machines: a server that runs until stopped',
    '.venv/bin/python scripts/sweep.py SPEC --out DIR --scheduler': 'needs the cluster of '
                 'the two commands above',
    'mkdir -p ~/rehab_ws/src': 'a system ROS 2 Jazzy (/opt/ros/jazzy) workspace in the '
                 'home directory; it installs packages',
    'pip install': 'installs packages',
    'cd ~/rehab_ws': 'needs /opt/ros/jazzy',
    'source install/setup.bash': 'the /opt/ros/jazzy workspace above',
    'ros2 run rehab_robot plant': 'the /opt/ros/jazzy workspace above',
    'REPO=$PWD': 'a colcon build of every package in /tmp/rehab_ws (minutes); '
                 'tests/test_packaging.py builds and runs the same packages',
    'mkdir -p /tmp/rehab_ws/src': 'the colcon build above',
    'cd /tmp/rehab_ws': 'the colcon build above',
    '. install/setup.sh': 'the colcon build above',
}

# script -> {flag: (cap, add when absent)}: long runs cut short; a text cap is a value
# added when the flag is absent
CUTS = {
    'bringup.py': {'--duration': (3.0, True)},
    'simulate.py': {'--duration': (3.0, True), '--seeds': (3, False)},
    'reproduce_paper.py': {'--duration': (1.5, True), '--seeds': (2, False),
                           '--scenarios': ('circle', True)},
    'latency_sweep.py': {'--duration': (1.2, True), '--max-ms': (2.0, True),
                         '--resolution-ms': (0.5, True)},
    # longer than the 5 s a spec may fix as run.settle_s (wall_default.yaml)
    'sweep.py': {'--duration': (6.0, True), '--limit': (10, True)},
    'mujoco_results.py': {'--duration': (1.5, True), '--seeds': (1, True)},
    'baselines.py': {'--seeds': (1, True), '--scale': (0.1, True)},
}
# a graph study through every law: one run of it is the example
GRAPH_STUDY = ('--engine graph', ['--modes', 'output_feedback'])
# the pages' "your value here": <word> and upper-case words, and what stands in for them
# (a bag's name: rosbag2_<date>-<time>, as the recorder names it; bash expands the glob)
ANGLED = {'date': '????_??_??', 'time': '??_??_??'}
PLACEHOLDERS = {'BAG': 'recordings/rosbag2_????_??_??-??_??_??'}
# exit codes that mean the example ran: 0, and for a wall-clock run 3 as well (a safety
# event: on a loaded machine a late tick trips a watchdog, which the run reports)
WALL_CLOCK_EXITS = (0, 3)
# script -> the shell that makes the situation the page's command is for ({arg}: its
# first argument)
PRECONDITIONS = {
    # "after a SIGKILL": the recorder killed before it wrote the bag's metadata.yaml
    'repair_bag.py': 'rm {arg}/metadata.yaml',
}
COMMAND_TIMEOUT_S = 600.0


@dataclass
class Block:
    page: Path
    lang: str
    text: str
    line: int


def blocks(page: Path) -> list[Block]:
    text = page.read_text()
    out = []
    for m in re.finditer(r'^(```|~~~)[ \t]*([\w-]*)[^\n]*\n(.*?)^\1[ \t]*$', text,
                         flags=re.S | re.M):
        out.append(Block(page, m.group(2).lower(), m.group(3),
                         text.count('\n', 0, m.start()) + 1))
    return out


def table_commands(page: Path) -> list[str]:
    """Commands in the cells of the page's tables (`python scripts/...`, `make ...`)."""
    cells = []
    for line in page.read_text().splitlines():
        if line.lstrip().startswith('|'):
            cells += re.findall(r'`((?:python|\.venv/bin/python|make) [^`]+)`', line)
    return cells


def shell_lines(text: str) -> list[tuple[str | None, str]]:
    """(terminal, command) of a bash block: continuations joined, comments dropped;
    ``terminal`` is the last ``# terminal N`` comment above the command, if any."""
    out, terminal = [], None
    for raw in re.sub(r'[ \t]*\\\n\s*', ' ', text).splitlines():
        comment = re.match(r'\s*#\s*(terminal \d+)', raw)
        if comment:
            terminal = comment.group(1)
        command = re.sub(r'(^|\s)#.*$', '', raw).strip()
        if command:
            out.append((terminal, command))
    return out


def skip_reason(command: str) -> str | None:
    bare = re.sub(r'^(nice -n \d+ )?python ', '', command)
    for start, why in SKIP.items():
        if start.endswith('$') and start[:-1] in (bare, command):
            return why
        if not start.endswith('$') and (bare.startswith(start) or command.startswith(start)):
            return why
    return None


def _set_flag(command: str, flag: str, cap, add: bool) -> str:
    m = re.search(rf'(?<=\s){re.escape(flag)}(?:\s+|=)([^\s-][^\s]*)', command)
    if m is None:
        return f'{command} {flag} {cap:g}' if add and not isinstance(cap, str) else (
            f'{command} {flag} {cap}' if add else command)
    if isinstance(cap, str):
        return command
    try:
        value = float(m.group(1))
    except ValueError:
        return command
    if value <= cap:
        return command
    return command[:m.start(1)] + f'{cap:g}' + command[m.end(1):]


def cut_short(command: str, domain_id: int, port: int) -> str:
    """The command with its long parts cut (CUTS), its placeholders filled, the graph in
    the test's own ROS domain and the live view on a free port; in a list (a && b),
    each command by itself."""
    parts = re.split(r'(\s+(?:&&|\|\||;)\s+)', command)
    return ''.join(part if i % 2 else _cut_one(part, domain_id, port)
                   for i, part in enumerate(parts))


def _cut_one(command: str, domain_id: int, port: int) -> str:
    script = re.search(r'(?:^|\s)(?:\S*/)?scripts/(\w+\.py)\b', command)
    if script is not None:
        for flag, (cap, add) in CUTS.get(script.group(1), {}).items():
            command = _set_flag(command, flag, cap, add)
        if script.group(1) == 'reproduce_paper.py' and GRAPH_STUDY[0] in command:
            command += ' ' + ' '.join([*GRAPH_STUDY[1], '--domain-id', str(domain_id)])
        command = re.sub(r'--live(?=\s|$)(?!\s+\d)', f'--live {port}', command)
    command = re.sub(r'<([a-z]+)>', lambda m: ANGLED.get(m.group(1), m.group(0)), command)
    for word, value in PLACEHOLDERS.items():
        command = re.sub(rf'(?<![\w/$]){word}(?![\w/])', value, command)
    return command


def precondition(command: str) -> str:
    """The shell line that sets up what ``command`` is for (PRECONDITIONS), or ''."""
    m = re.search(r'scripts/(\w+\.py)\s+([^\s-]\S*)', command)
    if m is None or m.group(1) not in PRECONDITIONS:
        return ''
    return PRECONDITIONS[m.group(1)].format(arg=m.group(2)) + '\n'


def exits(command: str) -> tuple[int, ...]:
    return WALL_CLOCK_EXITS if re.search(r'--clock[ =]wall', command) else (0,)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def yaml_kind(text: str) -> str:
    data = yaml.safe_load(text)
    if isinstance(data, dict) and 'axes' in data:
        return 'sweep'
    if isinstance(data, dict) and data and all(
            isinstance(v, dict) and set(v) == {'ros__parameters'} for v in data.values()):
        return 'parameters'
    return 'unknown'


def file_name(text: str) -> str | None:
    """The file a YAML block's first line names (``# my_gains.yaml``), if any."""
    m = re.match(r'\s*#\s*([\w.-]+\.ya?ml)\s*$', text.splitlines()[0] if text else '')
    return m.group(1) if m else None


def scratch(tmp_path: Path) -> Path:
    work = tmp_path / 'page'
    work.mkdir()
    for name in LINKED:
        if (ROOT / name).exists():
            (work / name).symlink_to(ROOT / name)
    return work


def shell(script: str, work: Path, domain_id: int) -> subprocess.CompletedProcess:
    env = graph_env(domain_id)
    env['PATH'] = f'{ROOT / ".venv" / "bin"}:{env["PATH"]}'     # `python` is the venv's
    return subprocess.run(['bash', '-c', script], cwd=work, env=env, capture_output=True,
                          text=True, timeout=COMMAND_TIMEOUT_S)


def run_block(lines: list[tuple[str | None, str]], work: Path, domain_id: int
              ) -> list[str]:
    """Run one block's commands (terminals at once); the failures, described."""
    port = free_port()
    todo = [(t, cut_short(c, domain_id, port)) for t, c in lines if skip_reason(c) is None]
    if not todo:
        return []
    if any(t is not None for t, _ in todo):
        body = [f'( {c} ) > part_{i}.log 2>&1 &\np{i}=$!' for i, (_, c) in enumerate(todo)]
        script = '\n'.join(body) + '\n' + '\n'.join(
            f'wait $p{i}; code=$?; case " {" ".join(map(str, exits(c)))} " in '
            f'*" $code "*) ;; *) echo failed with $code: {shlex.quote(c)}; '
            f'cat part_{i}.log; exit 1;; esac' for i, (_, c) in enumerate(todo))
        out = shell(script, work, domain_id)
        return [] if out.returncode == 0 else [out.stdout[-3000:] + out.stderr[-3000:]]
    failures = []
    for _, command in todo:
        out = shell('set -e\n' + precondition(command) + command, work, domain_id)
        if out.returncode not in exits(command):
            failures.append(f'{command}\n  exit {out.returncode}\n{out.stdout[-1500:]}\n'
                            f'{out.stderr[-3000:]}')
            break                      # the page's next commands may need this one
    return failures


def check_yaml(block: Block, work: Path, domain_id: int) -> list[str]:
    from rehab_config.errors import ConfigError
    from rehab_config.schema import DEFAULT_CONFIG_FILES, build_config, load_tree
    from rehab_sweep.spec import load_sweep
    where = f'{block.page.relative_to(ROOT)}:{block.line}'
    kind = yaml_kind(block.text)
    name = file_name(block.text) or f'block_{block.line}.yaml'
    (work / name).write_text(block.text)
    try:
        if kind == 'sweep':
            load_sweep(text=block.text)
            out = run_block([(None, f'python scripts/sweep.py {name} --out results/{name}')],
                            work, domain_id)
            return [f'{where}: the sweep fails: {f}' for f in out]
        if kind == 'parameters':
            build_config(load_tree([*DEFAULT_CONFIG_FILES, work / name]))
            return []
    except ConfigError as err:
        return [f'{where}: refused: {err}']
    return [f'{where}: a YAML block that is neither a sweep spec nor a parameter file']


def page_examples(page: Path) -> list[Block | str]:
    """The page's examples in order: YAML blocks first (a command may use their files),
    then the bash blocks, then the table commands."""
    found = [b for b in blocks(page) if b.lang in ('yaml', 'yml')]
    found += [b for b in blocks(page) if b.lang in ('bash', 'sh', 'shell')]
    return [*found, *table_commands(page)]


def needs_graph(page: Path) -> bool:
    text = '\n'.join(b.text if isinstance(b, Block) else b for b in page_examples(page))
    return bool(re.search(r'bringup\.py|--engine graph|minimal_driver\.py', text))


def page_params():
    for page in PAGES:
        if not page_examples(page):
            continue
        marks = [pytest.mark.slow] + ([pytest.mark.graph] if needs_graph(page) else [])
        yield pytest.param(page, id=str(page.relative_to(ROOT)), marks=marks)


@pytest.mark.parametrize('page', list(page_params()))
def test_every_example_of_the_page_runs(page, tmp_path):
    work = scratch(tmp_path)
    domain_id = new_domain_id()
    failures = []
    for example in page_examples(page):
        if isinstance(example, Block) and example.lang in ('yaml', 'yml'):
            failures += check_yaml(example, work, domain_id)
        else:
            text = example.text if isinstance(example, Block) else example
            failures += run_block(shell_lines(text), work, domain_id)
    assert failures == []
    if page == README:
        readme_sweep_shows_a_break(work)


def readme_sweep_shows_a_break(work: Path) -> None:
    """The README's sweep maps where a law breaks: its runs hold stable and unstable."""
    from rehab_sweep.table import read_table
    (sweep,) = [c for c in table_commands(README) if 'scripts/sweep.py' in c]
    out = work / re.search(r'--out\s+(\S+)', sweep).group(1)
    stable = read_table(out).column('stable').to_pylist()
    assert True in stable and False in stable, stable


# ------------------------------------------------------------------ the extraction itself
def test_the_examples_are_found_on_every_page_that_has_them():
    assert blocks(README) and table_commands(README)
    kinds = {yaml_kind(b.text) for p in PAGES for b in blocks(p) if b.lang == 'yaml'}
    assert 'sweep' in kinds and 'unknown' not in kinds


def test_the_sweeps_guide_spec_is_accepted_by_the_sweep():
    from rehab_sweep.spec import load_sweep
    (spec,) = [b for b in blocks(ROOT / 'docs' / 'guides' / 'sweeps.md')
               if b.lang == 'yaml' and yaml_kind(b.text) == 'sweep']
    assert load_sweep(text=spec.text, limit=1).points


def test_commands_are_joined_cut_short_and_filled_in():
    text = ('# terminal 1: a\npython scripts/bringup.py --clock wall --duration 10 \\\n'
            '    --live   # serves\n# terminal 2: b\npython examples/x.py --duration 12\n')
    assert shell_lines(text) == [
        ('terminal 1', 'python scripts/bringup.py --clock wall --duration 10 --live'),
        ('terminal 2', 'python examples/x.py --duration 12')]
    assert cut_short('python scripts/bringup.py --duration 10 --live', 7, 9000) == \
        'python scripts/bringup.py --duration 3 --live 9000'
    assert cut_short('python scripts/simulate.py --seeds 100 --workers 2', 7, 0) == \
        'python scripts/simulate.py --seeds 3 --workers 2 --duration 3'
    assert cut_short('python scripts/bringup.py --record r/bag && '
                     'python scripts/analyze.py BAG --dpi 300', 7, 0) == (
        'python scripts/bringup.py --record r/bag --duration 3 && '
        'python scripts/analyze.py recordings/rosbag2_????_??_??-??_??_?? --dpi 300')
    assert cut_short('python scripts/analyze.py recordings/rosbag2_<date>-<time>', 7, 0) == (
        'python scripts/analyze.py recordings/rosbag2_????_??_??-??_??_??')
    assert exits('python scripts/bringup.py --clock wall') == (0, 3)
    assert exits('python scripts/bringup.py') == (0,)
    assert precondition('python scripts/repair_bag.py r/b  # x') == 'rm r/b/metadata.yaml\n'
    assert precondition('python scripts/analyze.py r/b') == ''
    assert cut_short('python scripts/reproduce_paper.py --engine graph', 7, 0) == (
        'python scripts/reproduce_paper.py --engine graph --duration 1.5 --scenarios circle '
        '--modes output_feedback --domain-id 7')
    assert cut_short('python scripts/reproduce_paper.py --scenarios step', 7, 0) == (
        'python scripts/reproduce_paper.py --scenarios step --duration 1.5')
    assert skip_reason('make test') and skip_reason('python scripts/simulate.py') is None
    external = 'python scripts/bringup.py --plant external --clock wall'
    assert skip_reason(external) and skip_reason(external + ' --duration 10') is None
