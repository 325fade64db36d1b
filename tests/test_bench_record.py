"""The benchmark record writer: the header names commit, date, machine and both loads."""
from rehab_analysis.bench_record import BenchmarkRecord


def test_a_record_holds_commit_machine_and_load_at_start_and_end(tmp_path):
    record = BenchmarkRecord('demo', 'Demo benchmark', directory=tmp_path)
    path = record.write('| figure | value |\n|---|---|\n| x | 1 |\n')
    text = path.read_text()
    assert path == tmp_path / 'demo.md'
    assert text.startswith('# Demo benchmark\n')
    for key in ('| commit | `', '| date | 20', '| machine | ',
                '| load average (1/5/15 min) at start | ',
                '| load average (1/5/15 min) at end | '):
        assert key in text, key
    assert ' cores, ' in text
    assert text.rstrip().endswith('| x | 1 |')


def test_the_commit_is_the_one_at_the_start(tmp_path, monkeypatch):
    # a record written after another benchmark's (a tracked file changed meanwhile)
    # still names the code that ran, not '+dirty'
    from rehab_analysis import bench_record
    monkeypatch.setattr(bench_record, 'code_commit', lambda: 'abc1234')
    record = BenchmarkRecord('demo', 'Demo benchmark', directory=tmp_path)
    monkeypatch.setattr(bench_record, 'code_commit', lambda: 'abc1234+dirty')
    assert '| commit | `abc1234` |' in record.write('x\n').read_text()


def test_only_a_change_outside_the_records_makes_the_commit_dirty(tmp_path, monkeypatch):
    import subprocess

    from rehab_analysis import bench_record

    def git(*args):
        subprocess.run(['git', '-c', 'user.name=t', '-c', 'user.email=t@t', *args],
                       cwd=tmp_path, check=True, capture_output=True)
    records = tmp_path / 'docs' / 'benchmarks'
    records.mkdir(parents=True)
    (records / 'offline.md').write_text('old\n')
    (tmp_path / 'code.py').write_text('x = 1\n')
    git('init', '-q')
    git('add', '.')
    git('commit', '-q', '-m', 'start')
    monkeypatch.setattr(bench_record, 'REPO_ROOT', tmp_path)
    monkeypatch.setattr(bench_record, 'BENCHMARK_DIR', records)
    clean = bench_record.code_commit()
    assert clean and not clean.endswith('+dirty') and clean != 'unknown'
    (records / 'offline.md').write_text('new record\n')      # another benchmark's record
    assert bench_record.code_commit() == clean
    (tmp_path / 'code.py').write_text('x = 2\n')               # code that would run
    assert bench_record.code_commit() == clean + '+dirty'
