"""The package builds with colcon as a ROS ament_python package and installs its executables
where `ros2 run stewart_vision <exe>` looks for them."""

import os
import shutil
import subprocess
import sys

import pytest

from repo_paths import ROOT

EXECUTABLES = ['pipeline', 'sim', 'camera', 'marker_detector', 'pose_estimator',
               'inverse_kinematics', 'leg_controller', 'monitor', 'calibrate_intrinsics',
               'calibrate_extrinsics', 'calibrate_paper', 'print_markers', 'viewer', 'report',
               'record', 'compile_kernels']


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    colcon = shutil.which('colcon') or os.path.join(os.path.dirname(sys.executable), 'colcon')
    if not os.path.exists(colcon):
        pytest.fail('colcon is not installed in this environment (see requirements.txt)')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'stewart_vision'
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info', 'bench_frames'))
    listing = subprocess.run([colcon, 'list'], cwd=ws, capture_output=True, text=True,
                             timeout=120)
    proc = subprocess.run([colcon, 'build', '--event-handlers', 'console_direct-'], cwd=ws,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return ws, listing.stdout


def test_colcon_sees_a_ros_ament_python_package(colcon_install):
    _, listing = colcon_install
    assert 'stewart_vision' in listing and '(ros.ament_python)' in listing, listing


def test_package_is_registered_in_the_ament_index(colcon_install):
    ws, _ = colcon_install
    prefix = ws / 'install' / 'stewart_vision'
    code = ('from ament_index_python.packages import get_package_prefix, '
            'get_package_share_directory as s; import os; print(get_package_prefix('
            '"stewart_vision")); print(os.path.exists(os.path.join(s("stewart_vision"), '
            '"config", "platform.yaml")))')
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(prefix), 'True']


@pytest.mark.parametrize('exe', EXECUTABLES)
def test_each_executable_is_installed_and_runs_help(colcon_install, exe):
    ws, _ = colcon_install
    prefix = ws / 'install' / 'stewart_vision'
    path = prefix / 'lib' / 'stewart_vision' / exe
    assert path.exists(), f'{path} missing: `ros2 run stewart_vision {exe}` would fail'
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=str(site))
    out = subprocess.run([sys.executable, str(path), '--help'], env=env, capture_output=True,
                         text=True, timeout=120, cwd=str(ws))
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'usage' in (out.stdout + out.stderr).lower()


def test_the_benchmarks_do_not_ship(colcon_install):
    # benchmarks/ is a package of the checkout (python -m benchmarks.<name>), not of the wheel.
    ws, _ = colcon_install
    site = next((ws / 'install' / 'stewart_vision' / 'lib').glob('python3*/site-packages'))
    assert (site / 'stewart_vision').is_dir()
    assert not (site / 'benchmarks').exists()
