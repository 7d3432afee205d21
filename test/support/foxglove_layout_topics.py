"""The shipped Foxglove layout file and the topics its panels open."""

import os

from repo_paths import ROOT

LAYOUT = os.path.join(ROOT, 'config', 'foxglove_layout.json')


def layout_topics(layout):
    topics = set()
    for key, cfg in layout['configById'].items():
        topics |= set(cfg.get('topics', {}))
        if 'imageMode' in cfg:
            topics.add(cfg['imageMode']['imageTopic'])
        topics |= {p['value'].split('.')[0] for p in cfg.get('paths', [])}
    return topics
