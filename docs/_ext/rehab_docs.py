"""Reference pages generated from the code at build time, so that they cannot go stale.

* ``_generated/parameters.md``: every key of the pydantic schema
  (``rehab_config.schema``), its value in ``config/`` and what the validator accepts;
  the meaning is the comment next to the field in ``schema.py``.
* ``_generated/cli.md``: the options of every script, from its ``build_parser()``.
* ``_generated/topics.md``: topic names and types from ``rehab_msgs_py.contract``, the
  QoS profiles from ``rehab_msgs_py.topics``.
* ``_generated/figures/estop_categories.png``: the safety guide's e-stop figure, two
  offline runs (``estop_figure.py``).

The hand-written reference pages pull these in with MyST's ``{include}``.  A script
without ``build_parser()`` or a topic without a description is a Sphinx warning, which
``make docs`` (``-W``) turns into a failed build.
"""
from __future__ import annotations

import importlib.util
import inspect
import io
import sys
import tokenize
import typing
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parents[1]
ROOT = DOCS.parent
GENERATED = DOCS / '_generated'
SCRIPTS = ROOT / 'scripts'

_SENTINEL = object()


# ------------------------------------------------------------------ Markdown helpers
def _cell(text: Any) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(_cell(c) for c in row) + ' |' for row in rows]
    return '\n'.join(lines) + '\n'


def _code(value: Any) -> str:
    return f'`{value}`' if value != '' else ''


# ------------------------------------------------------------------ parameters
def field_comments(model: type) -> dict[str, str]:
    """The comment on each field's line (or the comment lines just above it)."""
    try:
        source = inspect.getsource(model)
    except (OSError, TypeError):
        return {}
    comments: dict[str, str] = {}
    pending: list[str] = []
    line_comment: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            line_comment[tok.start[0]] = tok.string.lstrip('#').strip()
    for number, line in enumerate(source.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith('#'):
            pending.append(line_comment.get(number, ''))
            continue
        name = stripped.split(':', 1)[0].strip()
        if ':' in stripped and name.isidentifier() and name in model.model_fields:
            parts = pending + ([line_comment[number]] if number in line_comment else [])
            if parts:
                comments[name] = ' '.join(parts)
        pending = []
    return comments


def _probe(validator, value: Any) -> str | None:
    """What the field's validator says it expected for ``value`` (None: accepted)."""
    from pydantic_core import PydanticCustomError
    try:
        validator(value)
    except PydanticCustomError as err:
        return (err.context or {}).get('expected', err.message())
    except Exception as err:  # noqa: BLE001 (a validator that raises otherwise)
        return str(err)
    return None


def accepted(annotation: Any) -> str:
    """What a field accepts, in the validator's own words (``a positive number``)."""
    from pydantic import PlainValidator
    validators = [m.func for m in getattr(annotation, '__metadata__', ())
                  if isinstance(m, PlainValidator)]
    if not validators:
        origin = typing.get_origin(annotation)
        if origin in (typing.Union, getattr(__import__('types'), 'UnionType', None)):
            parts = [accepted(a) for a in typing.get_args(annotation)]
            return ' or '.join('none' if p == 'NoneType' else p for p in parts)
        return getattr(annotation, '__name__', str(annotation))
    check = validators[0]
    kind = _probe(check, _SENTINEL) or 'any value'
    for candidate in (-1.0, -1, [-1.0] * 2, [-1.0] * 8):
        said = _probe(check, candidate)
        if said is not None and said != kind:
            return said if said.startswith(('a ', 'an ')) else f'{kind}: {said}'
    return kind


def _models():
    from pydantic import BaseModel
    return BaseModel


def _value_text(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_value_text(v) for v in value) + ']'
    return str(value)


def parameter_rows(model: type, values: Any, prefix: str) -> list[list[str]]:
    """One row per leaf key of ``model``: key, value in config/, accepts, meaning."""
    BaseModel = _models()
    rows: list[list[str]] = []
    comments = field_comments(model)
    values = values if isinstance(values, dict) else {}
    for name, info in model.model_fields.items():
        key = info.alias or name
        path = f'{prefix}.{key}' if prefix else key
        annotation = info.annotation
        meta = tuple(info.metadata)
        if meta:
            annotation = typing.Annotated[(annotation, *meta)]
        origin = typing.get_origin(info.annotation)
        if isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel):
            rows += parameter_rows(info.annotation, values.get(key), path)
            continue
        if origin is dict:
            _, item = typing.get_args(info.annotation)
            entries = values.get(key) or {}
            if not (isinstance(item, type) and issubclass(item, BaseModel)):
                rows += _plain_rows(entries, path, comments.get(name, ''))
                continue
            if not entries:
                rows.append([_code(path + '.<name>'), '', f'a mapping of {item.__name__}',
                             comments.get(name, '')])
            for entry, body in entries.items():
                rows += parameter_rows(item, body, f'{path}.{entry}')
            continue
        if key in values:
            shown = _code(_value_text(values[key]))
        elif info.is_required():
            shown = 'required'
        else:
            default = info.get_default()
            shown = _code(_value_text(default.tolist() if hasattr(default, 'tolist')
                                      else default)) + ' (schema default)'
        rows.append([_code(path), shown, accepted(annotation), comments.get(name, '')])
    return rows


def _plain_rows(entries: dict, path: str, meaning: str) -> list[list[str]]:
    """The leaf keys of a mapping whose values no one model checks (the laws table; a
    law's gains, checked by that law's own model, rehab_config.registry)."""
    from rehab_config.schema import flatten
    flat = flatten(entries, path) if isinstance(entries, dict) else {}
    if not flat:
        return [[_code(path + '.<name>'), '', 'a mapping', meaning]]
    return [[_code(key), _code(_value_text(value)), '', meaning] for key, value in flat.items()]


def parameters_md() -> str:
    from rehab_config import schema
    tree = schema.load_tree(schema.DEFAULT_CONFIG_FILES)
    files = ', '.join(f'`config/{p.name}`' for p in schema.DEFAULT_CONFIG_FILES)
    out = [f'Values as in {files} (merged in that order).\n']
    sections = [(schema.SHARED, 'Every node (`/**`)')] + [
        (name, f'Node `{name}`') for name in schema.NODE_NAMES]
    tree_model = schema.ParameterTree
    for node, title in sections:
        field = next(n for n, f in tree_model.model_fields.items() if (f.alias or n) == node)
        model = tree_model.model_fields[field].annotation
        out.append(f'## {title}\n')
        if model.__doc__ and model.__module__ == schema.__name__:
            out.append(inspect.cleandoc(model.__doc__) + '\n')
        rows = parameter_rows(model, tree.get(node, {}), '')
        if rows:
            out.append(table(['key', 'value in config/', 'accepts', 'meaning'], rows))
        else:
            out.append('No keys of its own.\n')
    out.append('## Process options (`-p runtime.<key>:=<value>`)\n')
    out.append(inspect.cleandoc(schema.RuntimeParams.__doc__) + '\n')
    out.append(table(['key', 'value', 'accepts', 'meaning'],
                     parameter_rows(schema.RuntimeParams, {}, 'runtime')))
    return '\n'.join(out)


# ------------------------------------------------------------------ scripts
def load_script(path: Path):
    """Import ``scripts/NAME.py`` as a module (its ``main()`` is not run)."""
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(f'rehab_script_{path.stem}', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


BENCH = ROOT / 'bench'


def script_paths() -> list[Path]:
    """The user commands (scripts/) and the benchmarks and probes (bench/)."""
    return [p for directory in (SCRIPTS, BENCH)
            for p in sorted(directory.glob('*.py')) if not p.name.startswith('_')]


def repo_relative(value: Any) -> Any:
    """A default path inside the repository as the user types it (results/x, not this
    machine's /home/.../results/x); anything else unchanged."""
    if isinstance(value, Path) and value.is_absolute() and value.is_relative_to(ROOT):
        return value.relative_to(ROOT)
    if isinstance(value, str) and str(ROOT) in value:
        return value.replace(str(ROOT) + '/', '').replace(str(ROOT), '.')
    return value


def _option_row(action) -> list[str] | None:
    import argparse
    if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
        return None
    if action.option_strings:
        metavar = ''
        if action.nargs != 0:
            if action.choices is not None:
                metavar = ' {' + ','.join(map(str, action.choices)) + '}'
            else:
                metavar = ' ' + str(action.metavar or action.dest.upper())
        flags = ', '.join(f'`{flag}{metavar}`' for flag in action.option_strings)
    else:
        flags = f'`{action.metavar or action.dest}`'
    default = action.default
    if default in (None, False, argparse.SUPPRESS, []) or action.nargs == 0:
        shown = ''
    else:
        shown = _code(repo_relative(default))
    text = (action.help or '')
    if '%(' in text:
        text = text % {**vars(action), 'prog': '', 'default': default}
    return [flags, shown, text]


def cli_md(warn) -> str:
    out = []
    section = None
    for path in script_paths():
        if path.parent != section:
            section = path.parent
            out.append('## User commands (`scripts/`)\n' if section == SCRIPTS else
                       '## Benchmarks and probes (`bench/`)\n')
        module = load_script(path)
        build = getattr(module, 'build_parser', None)
        if build is None:
            warn(f'{path.parent.name}/{path.name} has no build_parser(): its options '
                 f'cannot be documented (docs/_ext/rehab_docs.py)')
            continue
        name = f'{path.parent.name}/{path.name}'
        parser = build()
        parser.prog = f'python {name}'
        out.append(f'### `{name}`\n')
        doc = inspect.cleandoc(module.__doc__ or parser.description or '')
        first = doc.split('\n\n')[0].replace('\n', ' ')
        if first:
            out.append(first + '\n')
        out.append('```text\n' + parser.format_usage().strip() + '\n```\n')
        rows = [row for a in parser._actions if (row := _option_row(a)) is not None]
        if rows:
            out.append(table(['option', 'default', 'meaning'], rows))
    return '\n'.join(out)


# ------------------------------------------------------------------ topics
# What each topic carries, from whom to whom (the names and types come from the code).
TOPIC_ROLES = {
    'JOINT_STATES': ('plant or driver → observer (output feedback) or controller; '
                     'reference (wall clock: the first sample fixes tick 0)',
                     '`name` = the two joints, `position` [rad], `header.stamp` = sample '
                     'time t_k; `velocity` only with a velocity sensor'),
    'REFERENCE': ('reference → controller',
                  'a horizon: the points of the next `REFERENCE_HORIZON_TICKS` ticks '
                  '(positions, velocities, accelerations), re-sent every '
                  '`REFERENCE_RESEND_TICKS` ticks; `header.stamp` = the stamp of tick 0'),
    'OBSERVER_STATES': ('observer → controller',
                        'the measured position and the estimated velocity, stamped with '
                        'the measurement it came from'),
    'COMMANDS': ('controller → plant or driver',
                 '`data` = [τ1, τ2] N m in joint order (ros2_control '
                 '`JointGroupEffortController` named `effort_controller`); the sample '
                 'stamp in `layout.dim[0].label` = `stamp_ns=<int>`'),
    'WRENCH': ('plant (handle force sensor) → controller (model-based)',
               'the user force f(t) [N] in `wrench.force.x/y`; only while a reader is '
               'matched'),
    'GROUND_TRUTH': ('simulated plant only', 'true position and velocity; only while a '
                     'reader is matched'),
    'CONTROLLER_STATUS': ('controller → analysis, plotting',
                          'named signals (`name` = the status fields below, `position` = '
                          'their values), stamped with the sample the step answered'),
    'SAFETY_STATE': ('every node → operator console, recorder',
                     'latched (transient local): each node\'s safety state (e-stop, stops, '
                     'second publishers, doubt), sent on every change, so a console that '
                     'subscribes late still sees it'),
    'CLOCK': ('plant → reference, recorder', 'sim clock only: the simulator owns time'),
    'DIAGNOSTICS': ('every node, 1 Hz', 'counts of rejected messages, steps, saturation, '
                    'watchdog and e-stop state, timing percentiles'),
    'ESTOP': ('anyone → controller, plant', '`true` engages the emergency stop; `false` '
              'is refused (release: the `~/reset_estop` service, at rest)'),
    'HOLD': ('plant → controller', '`true` while the robot side holds the arm after an '
             'outage (a node died); the controller keeps its law frozen, and re-enters from '
             'the held arm on `false` (release: `/plant/resume`, at rest)'),
    'RUN_INFO': ('plant, at the end', 'JSON: ticks, wall time, timing statistics'),
}


def _qos_text(profile) -> str:
    return (f'{profile.reliability.name}, {profile.history.name} {profile.depth}, '
            f'{profile.durability.name}')


def topics_md(warn) -> str:
    from rehab_msgs_py import contract, topics
    names = {getattr(contract, n): n for n in contract.__all__
             if isinstance(getattr(contract, n), str) and getattr(contract, n).startswith('/')}
    rows = []
    for topic, msg_type in contract.MESSAGE_TYPES.items():
        const = names.get(topic, '?')
        if const not in TOPIC_ROLES:
            warn(f'topic {topic} ({const}) has no description in docs/_ext/rehab_docs.py '
                 f'TOPIC_ROLES')
            continue
        route, contents = TOPIC_ROLES[const]
        contents = (contents.replace('`REFERENCE_HORIZON_TICKS`',
                                     str(contract.REFERENCE_HORIZON_TICKS))
                    .replace('`REFERENCE_RESEND_TICKS`', str(contract.REFERENCE_RESEND_TICKS)))
        rows.append([f'`{topic}`', f'`{msg_type.replace("/msg/", "/")}`', route, contents])
    for const in sorted(set(TOPIC_ROLES) - set(names.values())):
        warn(f'TOPIC_ROLES names {const}, which rehab_msgs_py.contract does not define')
    out = [table(['topic', 'type', 'from → to', 'contents'], rows)]
    out.append('\n`/controller/status` fields, in order: '
               + ', '.join(f'`{f}`' for f in contract.STATUS_FIELDS) + '.\n')
    qos_rows = []
    for name in topics.__all__:
        value = getattr(topics, name)
        if name.startswith('QOS_') and hasattr(value, 'depth'):
            qos_rows.append([f'`{name}`', _qos_text(value)])
    out.append('\n## QoS profiles (`rehab_msgs_py.topics`)\n')
    out.append(table(['profile', 'reliability, history depth, durability'], qos_rows))
    return '\n'.join(out)


# ------------------------------------------------------------------ packages and API
def packages() -> list[str]:
    """The rehab packages under src/ (each an ament_python package), in name order."""
    return sorted(p.parent.name for p in (ROOT / 'src').glob('*/__init__.py'))


def _first_paragraph(doc: str | None) -> str:
    return inspect.cleandoc(doc or '').split('\n\n')[0].replace('\n', ' ')


def packages_md() -> str:
    rows = []
    for name in packages():
        module = importlib.import_module(name)
        rows.append([f'`{name}`', _first_paragraph(module.__doc__)])
    return table(['package', 'what it holds'], rows)


def modules_of(package: str) -> list[str]:
    import pkgutil
    module = importlib.import_module(package)
    names = [package]
    for info in pkgutil.iter_modules(module.__path__):
        if not info.name.startswith('_') and info.name not in ('setup',):
            names.append(f'{package}.{info.name}')
    return names


def api_md() -> str:
    out = []
    for package in packages():
        out.append(f'## `{package}`\n')
        for name in modules_of(package):
            options = ':members:\n' if name != package else ':no-members:\n'
            out.append(f'```{{automodule}} {name}\n{options}```\n')
    return '\n'.join(out)


# ------------------------------------------------------------------ Sphinx hook
def write_generated(warn=print) -> list[Path]:
    GENERATED.mkdir(exist_ok=True)
    pages = {'parameters.md': parameters_md(), 'cli.md': cli_md(warn),
             'topics.md': topics_md(warn), 'packages.md': packages_md(),
             'api.md': api_md()}
    written = []
    for name, text in pages.items():
        path = GENERATED / name
        if not path.exists() or path.read_text() != text:   # unchanged: no rebuild
            path.write_text(text)
        written.append(path)
    import estop_figure
    written.append(estop_figure.write_figure(GENERATED / 'figures' / 'estop_categories.png'))
    return written


def _on_builder_inited(app) -> None:
    from sphinx.util import logging
    logger = logging.getLogger(__name__)
    write_generated(warn=lambda message: logger.warning(message))


def setup(app):
    app.connect('builder-inited', _on_builder_inited)
    return {'version': '1', 'parallel_read_safe': True, 'parallel_write_safe': True}
