"""camera_info_manager's conventions without ROS: where a camera's calibration lives
(``camera_info_url``), reading it, checking a new one (``set_camera_info``) and saving it.

URLs, as camera_info_manager takes them:

* ``file:///abs/path.yaml``: a camera_calibration_parsers YAML file;
* ``package://<pkg>/<path>.yaml``: a file inside an installed package's share directory
  (resolved by a function the caller gives, ament_index_python's in the ROS shell);
  read-only: ``set_camera_info`` does not write into an installed package;
* empty: ``${ROS_HOME}/camera_info/${NAME}.yaml`` (ROS_HOME: ``$ROS_HOME``, else
  ``~/.ros``), used when it exists.

``${NAME}`` (the camera name) and ``${ROS_HOME}`` are substituted in any URL. Anything else (an
unknown scheme, a relative ``file://`` path, a file that is not ``.yaml``) is a
:class:`CameraInfoUrlError` with one line saying what is accepted.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from stewart_vision.camera.model import (CameraModel, camera_info_problem, camera_info_to_yaml,
                                         load_camera_info)

YAML_SUFFIXES = ('.yaml', '.yml')
ACCEPTED = 'file:///path/to/calibration.yaml, package://<package>/<path>.yaml or empty'


class CameraInfoUrlError(ValueError):
    """A camera_info_url that cannot be used, with one line saying why."""


@dataclass(frozen=True)
class CalibrationUrl:
    """A resolved camera_info_url: ``kind`` 'file', 'package' or 'default' (the URL was
    empty) and the file it names (which need not exist)."""
    url: str
    kind: str
    path: Path

    @property
    def writable(self) -> bool:
        return self.kind != 'package'


def ros_home(env=None) -> Path:
    """``$ROS_HOME``, else ``$HOME/.ros`` (as rcutils and camera_info_manager use it)."""
    env = os.environ if env is None else env
    if env.get('ROS_HOME'):
        return Path(env['ROS_HOME']).expanduser()
    return Path(env.get('HOME') or os.path.expanduser('~')) / '.ros'


def default_path(camera_name: str, env=None) -> Path:
    return ros_home(env) / 'camera_info' / f'{camera_name}.yaml'


def resolve_url(url: str, camera_name: str,
                package_share: Callable[[str], str] | None = None,
                env=None) -> CalibrationUrl:
    """The file ``url`` names for camera ``camera_name``. ``package_share(pkg)`` gives an
    installed package's share directory (raising LookupError or OSError when it is not
    installed). Raises CameraInfoUrlError."""
    given = url
    text = (url or '').strip()
    if not text:
        return CalibrationUrl('', 'default', default_path(camera_name, env))
    text = text.replace('${NAME}', camera_name).replace('${ROS_HOME}', str(ros_home(env)))
    if text.startswith('file://'):
        path = text[len('file://'):]
        if not path.startswith('/'):
            raise CameraInfoUrlError(f'camera_info_url {given!r}: a file URL needs an absolute '
                                     'path, file:///path/to/calibration.yaml')
        kind = 'file'
        full = Path(path)
    elif text.startswith('package://'):
        package, _, rel = text[len('package://'):].partition('/')
        if not package or not rel:
            raise CameraInfoUrlError(f'camera_info_url {given!r}: a package URL is '
                                     'package://<package>/<path>.yaml')
        if package_share is None:
            raise CameraInfoUrlError(f'camera_info_url {given!r}: package URLs cannot be '
                                     'resolved here')
        try:
            share = package_share(package)
        except (LookupError, OSError, ValueError) as exc:
            raise CameraInfoUrlError(f'camera_info_url {given!r}: package {package!r} is not '
                                     f'installed ({exc})') from None
        kind = 'package'
        full = Path(share) / rel
    else:
        raise CameraInfoUrlError(f'camera_info_url {given!r} is not one of: {ACCEPTED}')
    if full.suffix.lower() not in YAML_SUFFIXES:
        raise CameraInfoUrlError(f'camera_info_url {given!r}: the calibration must be a '
                                 'camera_calibration_parsers .yaml file')
    return CalibrationUrl(given, kind, full)


def load_calibration(where: CalibrationUrl, camera_name: str,
                     camera_info_file: str = '') -> tuple[CameraModel | None, str]:
    """The calibration a camera starts with, and where it came from: the URL's file when it
    exists ('url', or 'default' for the empty URL's ``~/.ros/camera_info/<name>.yaml``), else
    ``camera_info_file`` ('file'), else (None, ''). Raises ValueError for a file that exists
    but is not a calibration."""
    if where.path.is_file():
        return (load_camera_info(str(where.path), camera_name),
                'default' if where.kind == 'default' else 'url')
    if where.kind == 'package':
        raise ValueError(f'camera_info_url {where.url!r}: {where.path} does not exist')
    if camera_info_file:
        return load_camera_info(camera_info_file, camera_name), 'file'
    return None, ''


def new_calibration_problem(width, height, k, d, distortion_model: str,
                            current: CameraModel) -> str | None:
    """Why a calibration sent to ``set_camera_info`` cannot replace ``current`` (None when it
    can): a camera_info that is not a usable plumb_bob lens (camera_info_problem: NaN, K not
    9 numbers, fx or fy not positive, ...), another distortion model, or a size that is not
    the image's."""
    problem = camera_info_problem(width, height, k, d)
    if problem:
        return problem
    d = np.asarray(d, dtype=float).ravel()
    if distortion_model not in ('plumb_bob', '') or (not distortion_model and np.any(d)):
        return (f'distortion model {distortion_model!r} is not plumb_bob (the only one this '
                'package uses)')
    if d.size > 5 and np.any(d[5:]):
        return f'plumb_bob has five coefficients, got {d.tolist()}'
    if (int(width), int(height)) != (current.width, current.height):
        return (f'camera_info size {int(width)}x{int(height)} is not the image size '
                f'{current.width}x{current.height}')
    return None


def calibration_from_fields(current: CameraModel, k, d) -> CameraModel:
    """``current`` with a new K and D (its name, size and pose kept)."""
    d = np.asarray(d, dtype=float).ravel()[:5]
    return CameraModel(current.name, current.width, current.height,
                       np.asarray(k, dtype=float).reshape(3, 3), d if d.size else None,
                       current.pose)


def save_calibration(where: CalibrationUrl, camera: CameraModel) -> str | None:
    """Write ``camera`` as camera_calibration_parsers YAML where ``where`` points (creating
    its folder, ``~/.ros/camera_info/`` for the default; the file replaced in one rename);
    None when written, else why not (a package URL, a folder that cannot be written)."""
    if not where.writable:
        return (f'{where.url} is inside an installed package (read-only); set camera_info_url '
                'to a file:// URL to save calibrations')
    tmp = None
    try:
        where.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=where.path.parent, prefix=f'.{where.path.name}.')
        with os.fdopen(fd, 'w', encoding='utf-8') as f:
            f.write(camera_info_to_yaml(camera))
        os.replace(tmp, where.path)
        tmp = None
    except OSError as exc:
        return f'cannot write {where.path}: {exc.strerror or exc}'
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return None
