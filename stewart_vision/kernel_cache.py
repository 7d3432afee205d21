"""Where the compiled numba kernels are kept, and whether they are there yet (no rclpy; numba
is not imported here).

numba reads ``NUMBA_CACHE_DIR`` when it chooses a kernel's cache, at the ``@njit(cache=True)``
decoration. The kernel modules (``detection.edge_kernels``, ``estimation.multiview_kernels``)
import this module before ``numba``, and :func:`configure` (run at that import) sets it, so
this module is the one place that decides the cache directory:

1. ``NUMBA_CACHE_DIR`` when the user set it (never overridden);
2. else ``$STEWART_VISION_CACHE_DIR/<version>-<cpu>/numba``;
3. else ``$XDG_CACHE_HOME/stewart_vision/<version>-<cpu>/numba``
   (``~/.cache/stewart_vision/...`` without ``XDG_CACHE_HOME``).

``<version>`` is the installed package version, ``<cpu>`` the CPU numba compiles for
(``NUMBA_CPU_NAME`` or LLVM's host CPU name, e.g. ``znver4``) and the machine architecture. A
directory that cannot be written gives one warning line and a per-user temporary directory
instead (if that fails too, numba's own default).

Whether a start must compile is told by a stamp per kernel group and installed copy
(``stewart_vision-<group>-<hash of the package path>.stamp`` in the numba directory), written
after that group's warm-up: it records what numba's cache entries depend on (numba and Python
versions, the CPU, the kernel and warm-up sources by path and content hash). A missing or
different stamp means the next warm-up compiles.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import tempfile

ENV = 'STEWART_VISION_CACHE_DIR'
NUMBA_ENV = 'NUMBA_CACHE_DIR'
# Set beside NUMBA_CACHE_DIR when configure() chose it, so that a child process (which inherits
# both) can tell it from a directory the user chose and resolves its own.
_CHOSEN_ENV = 'STEWART_VISION_NUMBA_CACHE_DIR'
STAMP_FORMAT = 1
COMPILE_COMMAND = 'ros2 run stewart_vision compile_kernels'
_PKG = os.path.dirname(os.path.abspath(__file__))     # this installed copy of the package

_configured: str | None = None
_warmed: set[str] = set()       # the groups whose warm-up ran in this process


def package_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version
        try:
            return version('stewart_vision')
        except PackageNotFoundError:
            return 'unknown'
    except ImportError:     # pragma: no cover - Python without importlib.metadata
        return 'unknown'


def cpu_tag(env=None) -> str:
    """``<cpu name>-<arch>``, e.g. ``znver4-x86_64``: the CPU numba generates code for."""
    env = os.environ if env is None else env
    name = env.get('NUMBA_CPU_NAME', '')
    if not name:
        try:
            from llvmlite import binding     # numba's own backend; does not import numba
            name = binding.get_host_cpu_name()
        except Exception:  # noqa: BLE001 - no llvmlite: numba cannot run either
            name = 'cpu'
    arch = platform.machine() or 'unknown'
    return ''.join(c if c.isalnum() or c in '._-' else '_' for c in f'{name}-{arch}')


def cache_root(env=None) -> str:
    """The directory that holds one ``<version>-<cpu>`` folder per installed version."""
    env = os.environ if env is None else env
    if env.get(ENV):
        return os.path.abspath(os.path.expanduser(env[ENV]))
    xdg = env.get('XDG_CACHE_HOME', '')
    base = xdg if os.path.isabs(xdg) else os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'stewart_vision')


def default_numba_dir(env=None) -> str:
    """Where this version's kernels are cached when the user did not set NUMBA_CACHE_DIR."""
    return os.path.join(cache_root(env), f'{package_version()}-{cpu_tag(env)}', 'numba')


def user_numba_dir(env=None) -> str | None:
    """NUMBA_CACHE_DIR when the user set it (not when configure() did, in this or a parent
    process), else None."""
    env = os.environ if env is None else env
    value = env.get(NUMBA_ENV, '')
    if not value or value == env.get(_CHOSEN_ENV):
        return None
    return value


def numba_dir(env=None) -> str:
    """The numba cache directory the kernels use (before any fallback for writability)."""
    return user_numba_dir(env) or default_numba_dir(env)


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def configure(env=None, warn=None) -> str:
    """Set NUMBA_CACHE_DIR in ``env`` (os.environ) unless the user set it; return the
    directory in use ('' when numba is left to its default). Call before numba is imported;
    idempotent for os.environ."""
    global _configured
    real = env is None
    env = os.environ if real else env
    if real and _configured is not None and env.get(NUMBA_ENV, '') == _configured:
        return _configured
    warn = warn or (lambda line: print(line, file=sys.stderr, flush=True))
    mine = user_numba_dir(env)
    if mine:
        chosen = mine
    else:
        chosen = default_numba_dir(env)
        if not _writable(chosen):
            fallback = os.path.join(tempfile.gettempdir(), f'stewart_vision-{_user()}',
                                    f'{package_version()}-{cpu_tag(env)}', 'numba')
            if _writable(fallback):
                warn(f'[WARN] stewart_vision: cannot write the kernel cache {chosen}; using '
                     f'{fallback} (set {ENV} to a writable directory to keep it)')
                chosen = fallback
            else:
                warn(f'[WARN] stewart_vision: cannot write the kernel cache {chosen} nor '
                     f'{fallback}; numba uses its default (set {ENV} to a writable directory)')
                chosen = ''
        if chosen:
            env[NUMBA_ENV] = env[_CHOSEN_ENV] = chosen
    if real:
        _configured = env.get(NUMBA_ENV, '')
        if 'numba' in sys.modules:      # imported before us: let numba re-read the variable
            sys.modules['numba'].core.config.reload_config()
    return chosen


def _user() -> str:
    try:
        return str(os.getuid())
    except AttributeError:      # pragma: no cover - not POSIX
        return 'user'


# --- is a group compiled for this version? ------------------------------------------------------
def _sha256(path: str) -> str:
    with open(path, 'rb') as f:
        return hashlib.sha256(f.read()).hexdigest()


def fingerprint(files, env=None) -> dict:
    """What the cached code of a kernel group depends on. ``files``: its kernel module(s) (numba
    keys its cache on their path and content) and the module whose warm-up picks the
    signatures."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        numba_version = version('numba')
    except PackageNotFoundError:
        numba_version = 'unknown'
    return {'format': STAMP_FORMAT, 'package': package_version(), 'numba': numba_version,
            'python': sys.implementation.cache_tag, 'cpu': cpu_tag(env),
            'sources': {os.path.abspath(f): _sha256(f) for f in files}}


def stamp_path(group: str, env=None) -> str | None:
    """The group's stamp in the numba directory; one per installed copy of the package (as
    numba keeps one cache entry per source directory), so two checkouts of one version do not
    overwrite each other's."""
    d = (os.environ if env is None else env).get(NUMBA_ENV, '')
    copy = hashlib.sha1(_PKG.encode()).hexdigest()[:12]
    return os.path.join(d, f'stewart_vision-{group}-{copy}.stamp') if d else None


def is_warm(group: str, files, env=None) -> bool:
    """True when ``group``'s kernels were compiled into the cache for exactly these sources,
    this numba, Python and CPU (so a warm-up loads them instead of compiling)."""
    path = stamp_path(group, env)
    if path is None:
        return False
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f) == fingerprint(files, env)
    except (OSError, ValueError):
        return False


def mark_warm(group: str, files, env=None) -> None:
    """Record that ``group``'s warm-up has just filled the cache (no-op when unwritable)."""
    path = stamp_path(group, env)
    if path is None:
        return
    try:
        tmp = f'{path}.{os.getpid()}.tmp'
        with open(tmp, 'w', encoding='utf-8') as f:
            json.dump(fingerprint(files, env), f)
        os.replace(tmp, path)
    except OSError:
        pass


def compile_notice(what: str, seconds: float) -> str:
    """The one line a node logs before it compiles ``what`` (e.g. 'the detector kernels')."""
    return (f'compiling {what} for this CPU (first start, about {seconds:.0f} s; run '
            f'`{COMPILE_COMMAND}` after building to avoid this)')


# The kernel groups: the sources their cached code depends on (the kernel module, and the
# modules that call its kernels and whose warm-up picks the signatures), what the notice calls
# them, and their rough cold compile time on a 2-core machine (said before compiling).
GROUPS = {
    'detector': (('detection/edge_kernels.py', 'detection/detector.py', 'detection/config.py',
                  'detection/coarse.py', 'detection/outline.py', 'detection/edge_fit.py',
                  'detection/tracker.py', 'detection/jpeg_fit.py'),
                 'the detector kernels', 20.0),
    'estimator': (('estimation/multiview_kernels.py',), 'the estimator kernels', 30.0),
}


def group_files(group: str) -> tuple[str, ...]:
    return tuple(os.path.join(_PKG, *p.split('/')) for p in GROUPS[group][0])


def warm_up_group(group: str, compile_all, log=None) -> bool:
    """Run ``compile_all`` (which calls every kernel of ``group`` with the signatures used at
    run time); when the stamp says the cache is cold, first ``log`` the compile notice and
    afterwards write the stamp. Returns True when it was cold (numba compiled). Once per
    process: the compiled kernels stay in memory (an estimator built per camera_info change
    calls this again)."""
    if group in _warmed:
        return False
    files = group_files(group)
    warm = is_warm(group, files)
    if not warm and log is not None:
        _, what, seconds = GROUPS[group]
        log(compile_notice(what, seconds))
    compile_all()
    _warmed.add(group)
    if not warm:
        mark_warm(group, files)
    return not warm


configure()
