"""The Foxglove layout that opens the viewer's channels in one step (``config/foxglove_layout
.json``; Foxglove app: Layouts -> Import from file).

A 3-D panel on ``/scene`` (fixed frame base_link), the three cameras' images, and plots of the
leg extensions, their error against ground truth and the latency. ``python -m
stewart_vision.viz.foxglove_layout config/foxglove_layout.json`` regenerates the file.
"""

from __future__ import annotations

import argparse
import json
import sys

from stewart_vision.geometry.platform import load_platform
from stewart_vision.viz.foxglove_scene import (LATENCY_TOPIC, LEGS_TOPIC, SCENE_TOPIC,
                                               TF_TOPIC, image_topic)

_COLOURS = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b')


def _plot(title: str, paths: list[tuple[str, str]]) -> dict:
    return {'title': title, 'paths': [
        {'value': value, 'enabled': True, 'timestampMethod': 'receiveTime', 'label': label,
         'color': _COLOURS[i % len(_COLOURS)]} for i, (value, label) in enumerate(paths)],
        'showLegend': True, 'legendDisplay': 'floating', 'showXAxisLabels': True,
        'showYAxisLabels': True, 'isSynced': True, 'xAxisVal': 'timestamp',
        'followingViewWidth': 30}


def foxglove_layout(cameras: tuple[str, ...]) -> dict:
    """The layout as the Foxglove app exports it (configById + a split tree)."""
    legs = [(f'{LEGS_TOPIC}.extension_mm[{i}]', f'leg {i + 1}') for i in range(6)]
    errors = [(f'{LEGS_TOPIC}.error_mm[{i}]', f'leg {i + 1}') for i in range(6)]
    config = {
        '3D!scene': {
            'followMode': 'follow-none', 'followTf': 'base_link', 'scene': {},
            'transforms': {}, 'layers': {},
            'topics': {SCENE_TOPIC: {'visible': True}, TF_TOPIC: {'visible': True}},
            'cameraState': {'distance': 1.1, 'perspective': True, 'phi': 50, 'thetaOffset': 0,
                            'targetOffset': [0, 0, 0.15], 'target': [0, 0, 0],
                            'targetOrientation': [0, 0, 0, 1], 'fovy': 45, 'near': 0.01,
                            'far': 100},
        },
        'Plot!legs': _plot('leg extensions (mm)', legs),
        'Plot!errors': _plot('leg error against ground truth (mm)', errors),
        'Plot!latency': _plot('latency (ms)', [(f'{LATENCY_TOPIC}.latency_ms', 'latency')]),
    }
    images = []
    for cam in cameras:
        key = f'Image!{cam}'
        config[key] = {'imageMode': {'imageTopic': image_topic(cam)}}
        images.append(key)
    image_column = {'first': images[0], 'second': {
        'first': images[1], 'second': images[2], 'direction': 'column',
        'splitPercentage': 50}, 'direction': 'column', 'splitPercentage': 33.3} \
        if len(images) == 3 else images[0]
    plots = {'first': 'Plot!legs', 'second': {'first': 'Plot!errors', 'second': 'Plot!latency',
                                              'direction': 'row', 'splitPercentage': 50},
             'direction': 'row', 'splitPercentage': 34}
    return {
        'configById': config, 'globalVariables': {}, 'userNodes': {}, 'linkedGlobalVariables': [],
        'playbackConfig': {'speed': 1, 'messageOrder': 'receiveTime'},
        'layout': {'first': {'first': '3D!scene', 'second': image_column, 'direction': 'row',
                             'splitPercentage': 70},
                   'second': plots, 'direction': 'column', 'splitPercentage': 65},
    }


def layout_json(cameras: tuple[str, ...]) -> str:
    return json.dumps(foxglove_layout(cameras), indent=2) + '\n'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('output', help='JSON to write (config/foxglove_layout.json)')
    args = parser.parse_args(argv)
    with open(args.output, 'w', encoding='utf-8') as f:
        f.write(layout_json(load_platform().cameras.names))
    return 0


if __name__ == '__main__':
    sys.exit(main())
