"""The numba kernel cache (issue 22 item 1): where it is, the stamp that tells a cold start,
and the one line a node logs before compiling."""

import os
import re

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
