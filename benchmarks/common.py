"""What the benchmarks share: the machine they ran on, the repository's paths, the markdown
tables they print and the results file each writes.

Every benchmark runs from the repository root as ``python -m benchmarks.<name> ...`` and ends
in :func:`run`, which records what it printed. Each markdown table of the output (a block of
``|`` lines whose second line is the ``|---|`` rule) becomes a table of the results file, titled
by the last line printed before it; the file also holds the machine, the commit, the date (UTC),
the command line and the 1-minute load average at start and end (the machine is shared, so the
load says how far to trust a timing). ``--results PATH`` picks the file (default
``benchmarks/results/<name>.json``), ``--no-results`` writes none (dev/test.sh's small runs must
not overwrite the full-size results that docs/performance.md is generated from:
``python -m benchmarks.report``).
"""

from __future__ import annotations

import datetime
import io
import json
import os
import platform
import shlex
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS_DIR = os.path.join(ROOT, 'benchmarks', 'results')


# --- the machine ---------------------------------------------------------------------------------
def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (else platform.processor())."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown CPU'


def machine_line() -> str:
    return f'{cpu_model()}, {os.cpu_count()} logical cores'


def machine_info() -> str:
    """The line the accuracy benchmarks print first: CPU, OS, Python, numpy and MuJoCo."""
    import mujoco
    import numpy as np
    return (f'CPU: {cpu_model()} ({os.cpu_count()} logical cores); {platform.platform()}; '
            f'Python {platform.python_version()}, numpy {np.__version__}, '
            f'MuJoCo {mujoco.__version__}')


def load_1min() -> float:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return float('nan')


def machine() -> dict:
    """What a results file says about the machine (the load average is added by :func:`run`)."""
    import numpy as np
    try:
        import mujoco
        mujoco_version = mujoco.__version__
    except ImportError:
        mujoco_version = None
    return {'cpu': cpu_model(), 'cores': os.cpu_count(), 'os': platform.platform(),
            'python': platform.python_version(), 'numpy': np.__version__,
            'mujoco': mujoco_version}


def _git(*args) -> str:
    return subprocess.run(['git', *args], cwd=ROOT, capture_output=True, text=True,
                          check=False).stdout.strip()


def changed_files() -> list[str]:
    """The tracked files that differ from HEAD (the results files and the page made from them
    do not count: they do not change what is measured)."""
    out = _git('diff', '--name-only', 'HEAD', '--', '.', ':!benchmarks/results',
               ':!docs/performance.md')
    return out.splitlines()


def commit() -> str:
    """git rev-parse HEAD, '-dirty' when a tracked file differs (:func:`changed_files`)."""
    return (_git('rev-parse', 'HEAD') or 'unknown') + ('-dirty' if changed_files() else '')


# --- tables --------------------------------------------------------------------------------------
def cells(line: str) -> list[str]:
    """The cells of a markdown table line, stripped."""
    return [c.strip() for c in line.strip().strip('|').split('|')]


def is_rule(line: str) -> bool:
    return line.startswith('|') and set(line.replace('|', '').strip()) <= set('-: ') \
        and '-' in line


def parse_tables(text: str) -> list[dict]:
    """The markdown tables of a benchmark's output: title (the last non-blank line before the
    table, '' if none), columns, rows (cells as printed) and align (each column's rule)."""
    tables, title, lines, i = [], '', text.splitlines(), 0
    while i < len(lines):
        line = lines[i].rstrip()
        if line.startswith('|') and i + 1 < len(lines) and is_rule(lines[i + 1].rstrip()):
            columns = cells(line)
            align = cells(lines[i + 1])
            i += 2
            rows = []
            while i < len(lines) and lines[i].startswith('|'):
                rows.append(cells(lines[i]))
                i += 1
            tables.append({'title': title, 'columns': columns, 'align': align, 'rows': rows})
            title = ''
            continue
        if line.strip():
            title = line.strip()
        i += 1
    return tables


def markdown_table(table: dict) -> str:
    """A table of a results file as the markdown it was printed as."""
    align = table.get('align') or ['---'] * len(table['columns'])
    out = ['| ' + ' | '.join(table['columns']) + ' |', '|' + '|'.join(align) + '|']
    out += ['| ' + ' | '.join(row) + ' |' for row in table['rows']]
    return '\n'.join(out)


# --- the results file ----------------------------------------------------------------------------
def results_path(name: str) -> str:
    return os.path.join(RESULTS_DIR, f'{name}.json')


def add_results_args(parser) -> None:
    """--results PATH / --no-results, on each benchmark's parser (so that --help lists them)
    and on :func:`run`'s own."""
    parser.add_argument('--results', metavar='PATH',
                        help='where the results file goes (default benchmarks/results/'
                        '<benchmark>.json)')
    parser.add_argument('--no-results', action='store_true',
                        help='write no results file (small runs, CI)')


class _Tee(io.TextIOBase):
    """sys.stdout while a benchmark runs: writes through and keeps a copy."""

    def __init__(self, stream):
        self.stream, self.copy = stream, io.StringIO()

    def write(self, s):
        self.copy.write(s)
        return self.stream.write(s)

    def flush(self):
        self.stream.flush()

    def isatty(self):
        return self.stream.isatty()

    def fileno(self):
        return self.stream.fileno()


def run(name: str, main, argv: list[str] | None = None) -> int:
    """Run a benchmark's ``main(argv)`` and write its results file; return its exit code.

    A benchmark's single-mode child (``--child``, see graph_runner.run_child) prints JSON for
    its parent and writes nothing. A run that raises writes nothing either."""
    import argparse
    argv = sys.argv[1:] if argv is None else list(argv)
    if '--child' in argv:
        return main(argv)
    ap = argparse.ArgumentParser(add_help=False)
    add_results_args(ap)
    opts, _ = ap.parse_known_args(argv)
    if opts.no_results or '-h' in argv or '--help' in argv:
        return main(argv)
    started = datetime.datetime.now(datetime.timezone.utc)
    record = {'benchmark': name, 'machine': machine(), 'commit': commit(),
              'changed_files': changed_files(),
              'date': started.replace(microsecond=0).isoformat(),
              'command': ' '.join(['python', '-m', f'benchmarks.{name}',
                                   *map(shlex.quote, argv)])}
    record['machine']['load_1min_start'] = load_1min()
    tee, stdout = _Tee(sys.stdout), sys.stdout
    sys.stdout = tee
    try:
        code = main(argv)
    finally:
        sys.stdout = stdout
    record['machine']['load_1min_end'] = load_1min()
    record['exit_code'] = int(code or 0)
    output = tee.copy.getvalue()
    record['tables'] = parse_tables(output)
    record['output'] = output.splitlines()
    write_results(opts.results or results_path(name), record)
    return code


def write_results(path: str, record: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(record, f, indent=1, ensure_ascii=False)
        f.write('\n')
    print(f'results: {path}', file=sys.stderr)


def read_results(path: str) -> dict:
    with open(path, encoding='utf-8') as f:
        return json.load(f)
