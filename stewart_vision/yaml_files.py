"""Reading the project's YAML files (no rclpy): one place for the errors a user sees."""

from __future__ import annotations

import yaml


def read_yaml_mapping(path: str, what: str) -> dict:
    """The YAML mapping in ``path``. A missing or unreadable file, text that is not YAML, or a
    document that is not a mapping raises ValueError naming ``what`` (e.g. 'camera
    calibration') and the path."""
    try:
        with open(path, encoding='utf-8') as f:
            doc = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f'cannot read {what} {path!r}: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise ValueError(f'{what} {path!r} is not YAML: {exc}') from exc
    if not isinstance(doc, dict):
        raise ValueError(f'{what} {path!r} is not a YAML mapping')
    return doc
