"""The one writer of benchmark records: a Markdown page per benchmark in
``docs/benchmarks/<name>.md``, headed by the commit, the date, the machine and the load
average at the benchmark's start and end, so a figure is never quoted without them.

Usage::

    record = BenchmarkRecord('offline', 'Offline engine speed')   # load read here
    ...                                                           # the benchmark
    record.write(markdown_body)                                   # load read again
"""
from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from pathlib import Path

__all__ = ['BenchmarkRecord', 'machine_description', 'code_commit', 'BENCHMARK_DIR']

REPO_ROOT = Path(__file__).resolve().parents[2]
BENCHMARK_DIR = REPO_ROOT / 'docs' / 'benchmarks'


def code_commit() -> str:
    """The short commit of this checkout, '+dirty' with uncommitted changes outside the
    records (another benchmark's record, written before this one, changes no code)."""
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=10, check=True)
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no', '--',
                                '.', f':!{BENCHMARK_DIR.relative_to(REPO_ROOT)}'],
                               cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() + ('+dirty' if dirty.stdout.strip() else '')
    except (OSError, subprocess.SubprocessError):
        return 'unknown'


def _cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def machine_description() -> str:
    """'2 cores, <CPU model>, Linux 6.x' for the record's header."""
    return f'{os.cpu_count()} cores, {_cpu_model()}, {platform.system()} {platform.release()}'


def _load() -> str:
    return ' / '.join(f'{x:.2f}' for x in os.getloadavg())


class BenchmarkRecord:
    """One benchmark's page.  Create it before the benchmark runs (it reads the load
    average then) and call :meth:`write` with the Markdown body after."""

    def __init__(self, name: str, title: str, directory: Path | None = None):
        self.name, self.title = name, title
        self.directory = BENCHMARK_DIR if directory is None else Path(directory)
        self.started = _dt.datetime.now(_dt.UTC)
        self.load_start = _load()
        # the code that runs is the code at the start: an earlier benchmark's record,
        # written meanwhile, must not make this one's commit read '+dirty'
        self.commit = code_commit()

    def header(self) -> str:
        return '\n'.join([
            f'# {self.title}', '',
            '| | |', '|---|---|',
            f'| commit | `{self.commit}` |',
            f'| date | {self.started:%Y-%m-%d %H:%M} UTC |',
            f'| machine | {machine_description()} |',
            f'| load average (1/5/15 min) at start | {self.load_start} |',
            f'| load average (1/5/15 min) at end | {_load()} |', ''])

    @staticmethod
    def add_argument(parser, name: str) -> None:
        """--write-docs: a benchmark writes its tracked page only when asked."""
        parser.add_argument('--write-docs', action='store_true',
                            help=f'write the record to docs/benchmarks/{name}.md (tracked); '
                                 'otherwise it is only printed')

    def publish(self, body_md: str, write_docs: bool) -> Path | None:
        """With ``write_docs`` (--write-docs) :meth:`write` the page, else say where it
        would go; the caller prints the body."""
        if not write_docs:
            print(f'not written: docs/benchmarks/{self.name}.md (--write-docs writes it)')
            return None
        path = self.write(body_md)
        print(f'wrote {path}')
        return path

    def write(self, body_md: str) -> Path:
        """Write ``docs/benchmarks/<name>.md`` (header + body) and return its path."""
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f'{self.name}.md'
        path.write_text(self.header() + '\n' + body_md.rstrip() + '\n')
        return path
