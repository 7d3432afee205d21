"""The numba kernel cache (issue 22 item 1): where it is, the stamp that tells a cold start,
the one line a node logs before compiling, and a first start after compile_kernels that
publishes leg lengths within 15 s."""

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

from repo_paths import ROOT
from stewart_vision import kernel_cache as kc

VERSION_DIR = f'{kc.package_version()}-{kc.cpu_tag({})}'


# --- where the cache is -------------------------------------------------------------------------
def test_the_cache_is_under_home_cache_per_version_and_cpu(monkeypatch, tmp_path):
    monkeypatch.setenv('HOME', str(tmp_path))
    assert kc.numba_dir({}) == str(tmp_path / '.cache' / 'stewart_vision' / VERSION_DIR /
                                   'numba')
    assert re.fullmatch(r'[\w.+-]+-[\w.-]+-[\w.-]+', VERSION_DIR), VERSION_DIR
    # NUMBA_CPU_NAME (numba compiles for that CPU then) names the folder
    assert kc.cpu_tag({'NUMBA_CPU_NAME': 'generic'}).startswith('generic-')


def test_xdg_cache_home_then_the_env_var_then_a_user_numba_cache_dir_win(tmp_path):
    xdg = str(tmp_path / 'xdg')
    assert kc.numba_dir({'XDG_CACHE_HOME': xdg}) == os.path.join(
        xdg, 'stewart_vision', VERSION_DIR, 'numba')
    # a relative XDG_CACHE_HOME is invalid (XDG base directory spec): ignored
    assert kc.cache_root({'XDG_CACHE_HOME': 'rel'}) == kc.cache_root({})
    mine = str(tmp_path / 'mine')
    env = {'XDG_CACHE_HOME': xdg, kc.ENV: mine}
    assert kc.numba_dir(env) == os.path.join(mine, VERSION_DIR, 'numba')
    env['NUMBA_CACHE_DIR'] = str(tmp_path / 'numba_of_the_user')
    assert kc.numba_dir(env) == env['NUMBA_CACHE_DIR']


def test_configure_sets_numba_cache_dir_but_never_overrides_the_users(tmp_path):
    env = {kc.ENV: str(tmp_path / 'c')}
    chosen = kc.configure(env)
    assert chosen == env['NUMBA_CACHE_DIR'] == os.path.join(str(tmp_path / 'c'), VERSION_DIR,
                                                            'numba')
    assert os.path.isdir(chosen)
    # A child inherits both variables: with another STEWART_VISION_CACHE_DIR it resolves its own
    # (the inherited NUMBA_CACHE_DIR was ours, not the user's).
    child = dict(env, **{kc.ENV: str(tmp_path / 'd')})
    assert kc.configure(child) == os.path.join(str(tmp_path / 'd'), VERSION_DIR, 'numba')
    user = {'NUMBA_CACHE_DIR': str(tmp_path / 'user'), kc.ENV: str(tmp_path / 'e')}
    assert kc.configure(dict(user)) == str(tmp_path / 'user')
    assert not (tmp_path / 'e').exists()


def test_an_unwritable_cache_dir_falls_back_with_one_warning(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory')
    env, lines = {kc.ENV: str(blocker)}, []
    chosen = kc.configure(env, warn=lines.append)
    assert len(lines) == 1 and 'cannot write the kernel cache' in lines[0], lines
    assert chosen == env['NUMBA_CACHE_DIR'] and os.path.isdir(chosen)
    assert not chosen.startswith(str(blocker))


def test_the_process_cache_dir_is_set_before_numba_chose_the_kernels_cache():
    """The kernel modules import kernel_cache before numba, so every kernel's cache is in the
    configured directory (not __pycache__ beside the sources)."""
    from stewart_vision.detection import edge_kernels
    from stewart_vision.estimation import multiview_kernels
    chosen = os.environ['NUMBA_CACHE_DIR']
    assert chosen == kc.configure()
    for kernel in (edge_kernels.edge_points, multiview_kernels.levenberg_marquardt):
        assert kernel._cache.cache_path.startswith(chosen), kernel._cache.cache_path


# --- is it warm ---------------------------------------------------------------------------------
def test_the_stamp_tells_a_cold_cache_and_a_changed_source(tmp_path):
    src = tmp_path / 'kernels.py'
    src.write_text('x = 1\n')
    env = {'NUMBA_CACHE_DIR': str(tmp_path / 'numba')}
    os.makedirs(env['NUMBA_CACHE_DIR'])
    assert not kc.is_warm('g', [str(src)], env)
    kc.mark_warm('g', [str(src)], env)
    assert kc.is_warm('g', [str(src)], env)
    src.write_text('x = 2\n')
    assert not kc.is_warm('g', [str(src)], env)


def test_a_node_warm_up_says_one_line_before_compiling_when_cold(monkeypatch, tmp_path):
    """With no stamp, the detector's warm-up logs the notice once, before it compiles (or
    loads) a kernel, writes the stamp, and says nothing on the next start."""
    from stewart_vision.detection import detector, edge_kernels
    monkeypatch.setattr(kc, 'stamp_path', lambda group, env=None: str(tmp_path / group))
    monkeypatch.setattr(kc, '_warmed', set())       # as in a new process
    before = len(edge_kernels.edge_points.signatures)
    lines = []
    assert detector.warm_up(log=lambda line: lines.append(
        (line, len(edge_kernels.edge_points.signatures)))) is True
    assert len(lines) == 1, lines
    line, compiled_at_notice = lines[0]
    assert compiled_at_notice == before
    assert line.startswith('compiling the detector kernels for this CPU (first start, about')
    assert '`ros2 run stewart_vision compile_kernels`' in line
    assert len(edge_kernels.edge_points.signatures) == 1
    assert (tmp_path / 'detector').exists()
    lines.clear()
    assert detector.warm_up(log=lines.append) is False and lines == []
    kc._warmed.clear()                              # the next start: the stamp says warm
    assert detector.warm_up(log=lines.append) is False and lines == []


# --- the first start ----------------------------------------------------------------------------
def _lines(proc, out: queue.Queue):
    for line in proc.stdout:
        out.put(line)
    out.put(None)


def test_after_compile_kernels_the_first_start_publishes_leg_lengths_within_15_s(tmp_path):
    """Empty cache: compile_kernels compiles both groups into STEWART_VISION_CACHE_DIR; the
    pipeline started after it logs no compile notice and prints its first leg lengths within
    15 s at 320x240 (before: ~75 s of silent compiling on a 2-core machine; at 160x120 the
    pipeline publishes no leg lengths at all)."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('NUMBA_CACHE_DIR', 'STEWART_VISION_NUMBA_CACHE_DIR')}
    env[kc.ENV] = str(tmp_path)
    tool = [sys.executable, '-m', 'stewart_vision.tools.compile_kernels']
    check = subprocess.run(tool + ['--check'], env=env, cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert check.returncode == 1 and 'detector' in check.stdout, check.stdout + check.stderr
    proc = subprocess.run(tool, env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert re.fullmatch(r'detector kernels: compiled \d+ signatures in [\d.]+ s', lines[-3])
    assert re.fullmatch(r'estimator kernels: compiled \d+ signatures in [\d.]+ s', lines[-2])
    assert lines[-1] == f'kernel cache: {tmp_path / VERSION_DIR / "numba"}', lines
    check = subprocess.run(tool + ['--check'], env=env, cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert check.returncode == 0 and check.stdout.strip() == 'warm', check.stdout

    t0 = time.monotonic()
    pipeline = subprocess.Popen(
        [sys.executable, '-m', 'stewart_vision.ros.pipeline', '--ros-args', '-p', 'width:=320',
         '-p', 'height:=240'], env=env, cwd=ROOT, text=True, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT)
    out: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(pipeline, out), daemon=True).start()
    seen, first_legs = [], None
    try:
        while time.monotonic() - t0 < 15.0:
            try:
                line = out.get(timeout=0.2)
            except queue.Empty:
                continue
            if line is None:
                break
            seen.append(line)
            if re.search(r'legs mm: +-?\d', line):
                first_legs = time.monotonic() - t0
                break
    finally:
        pipeline.send_signal(signal.SIGINT)
        try:
            pipeline.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pipeline.kill()
    text = ''.join(seen)
    assert first_legs is not None, f'no leg lengths within 15 s of start:\n{text[-2000:]}'
    assert 'compiling the' not in text, text
    print(f'first leg lengths {first_legs:.1f} s after start (warm cache)')
