"""The README stays a short guide, and what the prose quotes agrees with the code.

The reference pages for topics, parameters, scripts and the API are generated from the
code at build time (docs/_ext/rehab_docs.py), so they need no check here.  What is left is
hand-written prose (README.md, docs/**/*.md): every topic name, parameter key, quoted
default and QoS depth in it is checked against the code.  `make docs` builds the site
itself (with -W); here only the cheap parts run.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rehab_config import schema
from rehab_msgs_py import contract

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / 'docs'
README = ROOT / 'README.md'
sys.path.insert(0, str(DOCS / '_ext'))
import check_links  # noqa: E402  (docs/_ext is not a package)


def prose_files() -> list[Path]:
    """README.md and the hand-written pages (not the generated ones, not benchmark records)."""
    pages = [p for p in DOCS.rglob('*.md')
             if not {'_generated', '_build', 'benchmarks'} & set(p.relative_to(DOCS).parts)]
    return [README, *sorted(pages)]


def code_spans(text: str) -> list[str]:
    """Inline code spans (`...`) outside fenced code blocks."""
    text = re.sub(r'^(```|~~~).*?^\1', '', text, flags=re.S | re.M)
    return re.findall(r'`([^`\n]+)`', text)


# ------------------------------------------------------------------ README
ISSUE_NUMBER = re.compile(r'\bissues?\s*#?\d+|(?<![\w&/])#\d+\b', re.I)
LOAD_AVERAGE = re.compile(r'\bload[\s-]+average|\bload\s+\d', re.I)


def readme_problems(text: str) -> list[str]:
    problems = []
    words = len(text.split())
    if words >= 1500:
        problems.append(f'{words} words (a guide stays under 1500)')
    problems += [f'issue number {m.group(0)!r}' for m in ISSUE_NUMBER.finditer(text)]
    problems += [f'load average {m.group(0)!r}' for m in LOAD_AVERAGE.finditer(text)]
    return problems


def test_readme_is_a_short_guide_without_issue_numbers_or_load_averages():
    assert readme_problems(README.read_text()) == []


def test_the_readme_check_catches_length_issue_numbers_and_load_averages():
    assert readme_problems('fine ' * 100) == []
    assert readme_problems('word ' * 1500) == ['1500 words (a guide stays under 1500)']
    assert readme_problems('as in issue 8, see #12') == [
        "issue number 'issue 8'", "issue number '#12'"]
    assert readme_problems('measured at load average 2.3') == [
        "load average 'load average'"]
    assert readme_problems('(load 1.9)') == ["load average 'load 1'"]


def test_readme_follows_the_guide_order():
    text = README.read_text()
    marks = ['![', 'make demo', 'make test', 'scripts/bringup.py --mode output_feedback',
             'reproduce_paper.py', '--record', '--live', '--plant external', '--seeds',
             'make docs']
    positions = [text.find(mark) for mark in marks]
    assert all(p >= 0 for p in positions), dict(zip(marks, positions, strict=True))
    assert positions == sorted(positions), dict(zip(marks, positions, strict=True))


# ------------------------------------------------------------------ facts in the prose
def parameter_values() -> dict[str, object]:
    """Every parameter path (leaves and the sections above them) -> value in config/."""
    tree = schema.load_tree(schema.DEFAULT_CONFIG_FILES)
    values: dict[str, object] = {}
    for node, section in tree.items():
        prefix = '' if node == schema.SHARED else node
        for key, value in schema.flatten(section, prefix).items():
            values[key] = value
            parts = key.split('.')
            for i in range(1, len(parts)):
                values.setdefault('.'.join(parts[:i]), None)
    for name, info in schema.RuntimeParams.model_fields.items():
        values[f'runtime.{name}'] = info.get_default()
    values['runtime'] = None
    return values


def summary_words() -> set[str]:
    """String literals of src/: the summary's keys (safety.safe_stops, timing....)."""
    words: set[str] = set()
    for path in (ROOT / 'src').rglob('*.py'):
        words |= set(re.findall(r"'([a-z_][a-z0-9_]*)'", path.read_text()))
    return words


PARAMETER_SECTIONS = ('robot', 'loop', 'run', 'safety', 'plant', 'observer', 'controller',
                      'runtime', 'scenarios')
SUMMARY_SECTIONS = ('safety', 'timing', 'recording')
KEY = re.compile(r'^(' + '|'.join(PARAMETER_SECTIONS) + r')\.[a-z0-9_.<>*]+$')
SERVICES = {f'/{node}/reset_estop' for node in ('controller', 'plant')} | {
    '/plant/hold', '/plant/resume'}
PATH_PREFIXES = ('/opt/', '/tmp/', '/dev/', '/proc/', '/usr/', '/etc/', '/home/')
DEPTH = re.compile(r'\b(?:KEEP_LAST|keep-last|keep last|depth)\s+(\d+)', re.I)


def qos_depths() -> set[int]:
    from rehab_msgs_py import topics
    return {getattr(topics, name).depth for name in topics.__all__
            if name.startswith('QOS_')}


def unknown_names(span: str, values: dict, words: set[str]) -> str | None:
    """Why ``span`` (an inline code span) names no topic or parameter of ours, else None."""
    if span.startswith('/') and not span.startswith((*PATH_PREFIXES, '/**')):
        name = re.split(r'[\s.\[{]', span, maxsplit=1)[0]
        known = (*contract.MESSAGE_TYPES, contract.ROBOT_DESCRIPTION,
                 contract.TRANSFORMS_CHANNEL)
        if name in SERVICES or any(name == t or name.startswith(t + '/') for t in known):
            return None
        return f'{span!r}: no such topic or service in rehab_msgs_py.contract'
    match = KEY.match(span.split(':')[0].split(' ')[0].split('=')[0])
    if match and not re.search(r'\.(py|ya?ml|xml|md|json|html)$', match.group(0)):
        key = re.sub(r'\.(\*|<[a-z_]+>)$', '', match.group(0))
        if key in values or (key.endswith('*') and any(k.startswith(key[:-1]) for k in values)):
            return None
        if (key.split('.')[0] in SUMMARY_SECTIONS
                and all(part in words for part in key.split('.')[1:])):
            return None                           # a key of the run summary
        return f'{span!r}: no such parameter in config/ (or summary key in src/)'
    return None


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return None


def wrong_defaults(text: str, values: dict) -> list[str]:
    """`key` = 20, `key: 20`, `key` defaults to 20: the value must be the one in config/."""
    problems = []
    quoted = re.compile(r'`(?P<key>[a-z_][a-z0-9_.]+)`\s*(?:=|defaults? to|is by default)\s*'
                        r'`?(?P<value>-?[\d.]+)'
                        r'|`(?P<key2>[a-z_][a-z0-9_.]+)\s*[:=]\s*(?P<value2>-?[\d.]+)`')
    for m in quoted.finditer(text):
        key, value = m.group('key') or m.group('key2'), m.group('value') or m.group('value2')
        if key not in values or values[key] is None:
            continue
        expected = values[key]
        said = _number(value.rstrip('.'))
        if isinstance(expected, (int, float)) and not isinstance(expected, bool) \
                and said is not None and said != float(expected):
            problems.append(f'`{key}` quoted as {value}, config/ has {expected}')
    return problems


def prose_problems(path: Path, values=None, words=None, depths=None) -> list[str]:
    values = parameter_values() if values is None else values
    words = summary_words() if words is None else words
    depths = qos_depths() if depths is None else depths
    text = path.read_text() if isinstance(path, Path) else path
    problems = [p for span in code_spans(text)
                if (p := unknown_names(span, values, words)) is not None]
    problems += wrong_defaults(text, values)
    problems += [f'QoS depth {m.group(0)!r}: the QoS profiles have depths {sorted(depths)}'
                 for m in DEPTH.finditer(text) if int(m.group(1)) not in depths]
    return problems


@pytest.fixture(scope='module')
def facts():
    return parameter_values(), summary_words(), qos_depths()


@pytest.mark.parametrize('path', prose_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_topics_parameters_defaults_and_qos_depths_in_the_prose_match_the_code(path, facts):
    assert prose_problems(path, *facts) == []


def test_the_prose_check_catches_a_stale_topic_key_default_and_depth(facts):
    text = ('Send `/rehab/e_stop` or `/rehab/estop`; set `safety.torque_limit`; '
            '`safety.command_timeout_ticks` = 25 ticks, `safety.command_timeout_ticks` = 20; '
            'the sim clock keeps KEEP_LAST 100, the latched topics KEEP_LAST 10; '
            'the summary counts `safety.safe_stops`.')
    assert prose_problems(text, *facts) == [
        "'/rehab/e_stop': no such topic or service in rehab_msgs_py.contract",
        "'safety.torque_limit': no such parameter in config/ (or summary key in src/)",
        '`safety.command_timeout_ticks` quoted as 25, config/ has 20',
        "QoS depth 'KEEP_LAST 100': the QoS profiles have depths [1, 10, 200, 3000]",
    ]


# ------------------------------------------------------------------ the site's tools
def test_the_link_check_finds_a_missing_page_and_a_missing_anchor(tmp_path):
    (tmp_path / 'index.html').write_text(
        '<a href="a.html#here">ok</a> <a href="a.html#gone">anchor</a> '
        '<a href="b.html">page</a> <a href="https://example.org/x">external</a> '
        '<a href="#top">self</a><h1 id="top">t</h1>')
    (tmp_path / 'a.html').write_text('<section id="here">a</section>')
    assert check_links.broken_links(tmp_path) == [
        'index.html: a.html#gone (no anchor #gone)',
        'index.html: b.html (no such file)',
    ]


def script_options() -> set[str]:
    """Every option string of every script's parser (scripts/ and bench/), read in a
    subprocess (importing the scripts sets process state); the docs' CLI page is
    generated from the same parsers, and a script without build_parser() fails here."""
    code = ('import json, sys; sys.path.insert(0, "docs/_ext"); import rehab_docs\n'
            'missing = []\n'
            'text = rehab_docs.cli_md(missing.append)\n'
            'assert not missing, missing\n'
            'options = set()\n'
            'for p in rehab_docs.script_paths():\n'
            '    assert f"### `{p.parent.name}/{p.name}`" in text, p\n'
            '    parser = rehab_docs.load_script(p).build_parser()\n'
            '    options |= {o for a in parser._actions for o in a.option_strings}\n'
            'print(json.dumps(sorted(options)))\n')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


# options that are not our scripts': ROS's own, Dask's cluster commands (the sweep guide
# starts a cluster by hand), the example driver's and the emulated CANopen drives'
DASK_OPTIONS = {'--host', '--port', '--nthreads', '--nworkers'}
OTHER_OPTIONS = {'--ros-args', '--params-file', '--help'} | DASK_OPTIONS | {
    flag for path in ('examples/minimal_driver.py', 'src/rehab_canopen/emulator.py')
    for flag in re.findall(r"add_argument\('(--[a-z-]+)'", (ROOT / path).read_text())}


def test_every_option_the_prose_names_is_an_option_of_a_script():
    options = script_options() | OTHER_OPTIONS
    unknown = {}
    for path in prose_files():
        text = path.read_text()
        for span in code_spans(text) + re.findall(r'^.*$', text, flags=re.M):
            for flag in re.findall(r'(?<![\w-])--[a-z][a-z0-9-]*', span):
                if flag not in options:
                    unknown.setdefault(str(path.relative_to(ROOT)), set()).add(flag)
    assert unknown == {}


# ------------------------------------------------------------------ pointers
# `README, "Driver contract"`, `docs/guides/sweeps.md ("The wall-clock default")`,
# `the README's safety section`: a file, then the heading it points to
QUOTED_POINTER = re.compile(
    r'(?P<file>\bREADME(?:\.md)?|\b[\w./-]+\.md)(?:\'s|’s)?[,:]?\s*\(?\s*(?:section\s+)?'
    r'["“](?P<title>[^"”]{2,80})["”]')
WORDED_POINTER = re.compile(
    r'(?P<file>\bREADME(?:\.md)?|\b[\w./-]+\.md)(?:\'s|’s)\s+(?P<title>[A-Za-z][\w -]{1,40}?)'
    r'\s+(?:section|table)\b')
DOC_PATH = re.compile(r'(?<![\w/.-])(?:docs/[\w/-]+|README)\.md\b')
POINTER_SOURCES = ('src', 'scripts', 'bench', 'tests', 'examples', 'config', 'docs')


def pointer_sources() -> list[Path]:
    """Every tracked text that may point into the docs: code, config and pages."""
    files = [README, ROOT / 'Makefile']
    for top in POINTER_SOURCES:
        files += [p for p in sorted((ROOT / top).rglob('*'))
                  if p.suffix in ('.py', '.md', '.yaml', '.xml')
                  and not {'_build', '_generated', '__pycache__'} & set(p.parts)]
    return files


def headings(path: Path) -> list[str]:
    text = re.sub(r'^(```|~~~).*?^\1', '', path.read_text(), flags=re.S | re.M)
    return [re.sub(r'[`*]', '', h).strip().lower()
            for h in re.findall(r'^#{1,6}\s+(.+)$', text, flags=re.M)]


def pointed_file(name: str, source: Path) -> Path | None:
    if name.startswith('README'):
        return README
    for base in (ROOT, source.parent, DOCS):
        if (base / name).is_file():
            return base / name
    matches = sorted(DOCS.rglob(Path(name).name))
    return matches[0] if len(matches) == 1 else None


def joined(text: str) -> str:
    """``text`` with its lines joined: a pointer may wrap in a comment, a docstring or
    two adjacent Python string literals."""
    text = re.sub(r"""['"][ \t]*\n\s*f?['"]""", '', text)
    return re.sub(r'\s*\n\s*(?:#+\s+|\*\s+)?', ' ', text)


def dead_pointers(text: str, source: Path) -> list[str]:
    """Pointers in ``text`` to a page that does not exist, or a heading it does not have."""
    problems = []
    text = joined(text)
    for pattern in (QUOTED_POINTER, WORDED_POINTER):
        for m in pattern.finditer(text):
            target = pointed_file(m.group('file'), source)
            title = ' '.join(m.group('title').split()).strip().lower()
            if target is None:
                problems.append(f'{m.group(0)!r}: no page {m.group("file")}')
            elif not any(title in h for h in headings(target)):
                problems.append(f'{m.group(0)!r}: {target.relative_to(ROOT)} has no '
                                f'heading {m.group("title")!r}')
    problems += [f'{m.group(0)!r}: no such page' for m in DOC_PATH.finditer(text)
                 if not (ROOT / m.group(0)).is_file()]
    return problems


def test_every_pointer_to_a_page_or_section_finds_it():
    found = {}
    for path in pointer_sources():
        if path == Path(__file__).resolve():
            continue                 # the examples of the check below
        problems = dead_pointers(path.read_text(), path)
        if problems:
            found[str(path.relative_to(ROOT))] = problems
    assert found == {}


def test_the_pointer_check_catches_a_missing_section_and_page():
    here = ROOT / 'src' / 'x.py'
    wrapped = ("'(docs/reference/clocks.md, \"Observer '\n    'discretization\")'\n"
               '# (README, "The graph,\n# one command")')
    assert dead_pointers(wrapped + " and the README's set up section", here) == []
    assert dead_pointers('see the README\'s safety section; README "Clocks"; '
                         "(clocks.md, 'x') docs/guides/gone.md", here) == [
        '\'README "Clocks"\': README.md has no heading \'Clocks\'',
        '"README\'s safety section": README.md has no heading \'safety\'',
        "'docs/guides/gone.md': no such page"]


# ------------------------------------------------------------------ one statement each
BIT_EXACT = re.compile(r'bit[ -]for[ -]bit|to the last bit|bitwise', re.I)
NOT_CLAIMED = re.compile(r'\bnot (?:claimed )?bit[ -]for[ -]bit', re.I)


def batch_exactness_claims(text: str) -> list[str]:
    """Sentences that call a batch run bit-exact: the one statement (tests/test_batch.py)
    is 'within 1e-9 absolute in every logged value'."""
    sentences = re.split(r'(?<=[.;!?])\s+', joined(text))
    return [s for s in sentences if re.search(r'\bbatch', s, re.I) and BIT_EXACT.search(s)
            and not NOT_CLAIMED.search(s)]


def test_the_batch_is_called_exact_to_1e_9_everywhere():
    found = {str(p.relative_to(ROOT)): claims for p in pointer_sources()
             if p != Path(__file__).resolve()
             and (claims := batch_exactness_claims(p.read_text()))}
    assert found == {}


def test_the_exactness_check_catches_a_bit_for_bit_batch():
    assert batch_exactness_claims('Run b of a batch equals its single run bit for bit. '
                                  'The graph is the single run bit for bit.') == [
        'Run b of a batch equals its single run bit for bit.']
    assert batch_exactness_claims('The batch is within 1e-9; it is not claimed bit for '
                                  'bit.') == []


def test_the_generated_reference_pages_show_no_path_of_this_machine():
    code = ('import sys; sys.path[:0] = ["docs/_ext", "src"]; import rehab_docs\n'
            'print(rehab_docs.cli_md(print), rehab_docs.parameters_md(), '
            'rehab_docs.topics_md(print))\n')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert '`--out DIR` | `results/reproduce_paper`' in out.stdout   # shown, as typed
    assert [p for p in (str(ROOT), str(Path.home())) if p in out.stdout] == []


def test_every_benchmark_page_is_written_by_a_script_in_bench():
    """A record nobody can regenerate goes stale unseen: each docs/benchmarks/NAME.md is
    the BenchmarkRecord('NAME', ...) of a script in bench/ (rt_stall.py: its --name)."""
    text = '\n'.join(p.read_text() for p in sorted((ROOT / 'bench').glob('*.py')))
    names = set(re.findall(r"BenchmarkRecord\(\s*'([a-z_]+)'", text))
    names |= set(re.findall(r"'--name', default='([a-z_]+)'", text))
    pages = {p.stem for p in (DOCS / 'benchmarks').glob('*.md')}
    assert pages and sorted(pages - names) == []
