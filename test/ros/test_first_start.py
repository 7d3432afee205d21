"""A first start after compile_kernels publishes leg lengths within 15 s, with no compile
notice (issue 22 item 1)."""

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
