"""Parameters that several nodes declare, defined once: the platform description file and the
camera names, whose default comes from the shipped platform description (its ``cameras.names``),
not from a list written again in each node."""

from __future__ import annotations

from stewart_vision.geometry.platform import Platform, load_platform
from stewart_vision.ros.parameter_spec import Param

PLATFORM_FILE = Param('platform_file', '', 'Platform description YAML; empty: the shipped '
                      'platform.yaml')
# The shipped description's camera names, the default of every node's `cameras`.
DEFAULT_CAMERAS = load_platform().cameras.names


def cameras_param(description: str) -> Param:
    return Param('cameras', DEFAULT_CAMERAS, description)


def check_camera_names(names, platform: Platform | None = None, exact: bool = False) -> tuple:
    """The camera names as a tuple; ValueError (one line, what is allowed) for an empty list,
    duplicates, or names the platform description does not have (with ``exact``: all of them,
    in its A, B, C order)."""
    names = tuple(str(n) for n in names)
    if not names or any(not n for n in names):
        raise ValueError(f'cameras must name at least one camera, got {list(names)}')
    if len(set(names)) != len(names):
        raise ValueError(f'cameras lists a camera twice: {list(names)}')
    if platform is not None:
        known = platform.cameras.names
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f'cameras {unknown} are not in the platform description '
                             f'{platform.source} (its cameras.names are {list(known)})')
        if exact and names != tuple(known):
            raise ValueError(f'cameras must be the platform\'s cameras for A, B, C in order, '
                             f'{list(known)}; got {list(names)}')
    return names
