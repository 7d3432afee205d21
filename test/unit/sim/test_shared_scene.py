"""One MuJoCo scene per process (sim/source.SharedScene): pinhole cameras of the same platform
and size share one model, their renders from parallel threads are pixel-identical to those of
a model per camera, and a scene state is posed once for the three cameras."""

import threading

import numpy as np

from stewart_vision.geometry.platform import load_platform
from stewart_vision.sim.simulation import demo_pose
from stewart_vision.sim.source import MujocoSource


def test_shared_scene_renders_match_a_model_per_camera():
    platform = load_platform()
    names = platform.cameras.names
    shared = [MujocoSource(platform, c, 160, 120, share=True) for c in names]
    own = [MujocoSource(platform, c, 160, 120, share=False) for c in names]
    try:
        scene = shared[0].scene
        assert all(s.scene is scene for s in shared) and scene.users == 3
        for k, t in enumerate((1.0, 2.5)):
            pose = demo_pose(platform, t)
            out = {}
            threads = [threading.Thread(target=lambda s=s: out.__setitem__(s.name,
                                                                           s.render(pose)))
                       for s in shared]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            for o in own:
                assert np.array_equal(o.render(pose), out[o.name])
            assert scene.poses_set == k + 1 and scene.renders == 3 * (k + 1)
    finally:
        for s in shared + own:
            s.close()
    assert scene.users == 0
