"""Record and replay through the ROS graph: ``record`` and ``pipeline`` as subprocesses (real
DDS, loopback, this run's domain), the bags read back independently with the ``mcap`` library's
reader and rclpy's deserializer (not rosbags, which writes them)."""

import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader, make_reader
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState

from repo_paths import ROOT
from ros_helpers import Spinner, exit_report, module, stamp_ns
from stewart_vision.camera.rig import nominal_cameras
from stewart_vision.estimation.motion import WINDOW_SETS
from stewart_vision.geometry.platform import load_platform
from stewart_vision.recording.replay import ReplayTimeline
from stewart_vision.ros.qos import SENSOR_QOS

CAMERAS = load_platform().cameras.names
# The simulated cameras of the recorded session: triggered (identical stamps) until the
# free-running sim cameras land (helper "sync"); then set FREE_RUNNING = True: the session runs
# with mujoco.trigger:=free_running, frame sets are counted per slowest camera and the truth is
# interpolated at each published stamp.
FREE_RUNNING = True
SIM_CAMERA_PARAMS = ['-p', 'mujoco.trigger:=free_running'] if FREE_RUNNING else []
# Each camera at its own phase (10 Hz), as three webcams run (the player: 0, 11 and
# 23 ms): the sets are skewed, so the replay goes through the skew compensation, not only the
# zero-skew case.
PHASES_S = {'camera_a': 0.0, 'camera_b': 0.011, 'camera_c': 0.023}
# Wall seconds of simulated session (after the pipeline is built): long enough that the sets a
# start costs (the synchroniser measuring the periods, the motion window filling: 3-4 sets)
# stay under 5 % of the session.
SESSION_S = 25.0
SMALL = ['-p', 'width:=320', '-p', 'height:=240']
# Legs replayed from JPEG (quality 90, 320x240) against the recorded truth; measured RMS
# 0.044 mm, max 0.14 mm (raw images: RMS 0.05 mm allowed above).
COMPRESSED_RMS_MM = 0.1
COMPRESSED_MAX_MM = 0.3


def start(cmd):
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def stop(proc, sig=signal.SIGINT, timeout=30.0):
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def read_topic(bag, topic, msg_type):
    """(log_time_ns, message) of one topic, read with the mcap library (seeking reader)."""
    with open(next(p for p in (bag / n for n in os.listdir(bag)) if p.suffix == '.mcap'),
              'rb') as f:
        return [(m.log_time, deserialize_message(m.data, msg_type))
                for _, _, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    """A simulated session (sim, three cameras, detector, estimator, IK, ground truth) recorded
    by ``record`` in another process, stopped with Ctrl-C (SIGINT)."""
    bag = tmp_path_factory.mktemp('bags') / 'session'
    phases = bag.parent / 'phases.yaml'
    phases.write_text(yaml.safe_dump({
        f'/**/{c}': {'ros__parameters': {'mujoco': {'phase_s': p}}} for c, p in PHASES_S.items()}))
    phase_args = ['--params-file', str(phases)] if FREE_RUNNING else []
    rec = start(module('record', '--output', str(bag)))
    try:
        pipe = subprocess.run(module('pipeline', '--duration', str(SESSION_S), '--quiet',
                                     '--ros-args', *SMALL, *SIM_CAMERA_PARAMS, *phase_args),
                              cwd=ROOT, capture_output=True, text=True, timeout=240)
        assert pipe.returncode == 0, exit_report(pipe.stderr, 2000)
    finally:
        rc, out, err = stop(rec)
    assert rc == 0, exit_report(err, 2000)
    return bag, out


def test_record_writes_a_rosbag2_mcap_bag_the_mcap_reader_reads(session):
    bag, out = session
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap'
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    for cam in CAMERAS:
        for leaf in ('image_raw', 'camera_info', 'camera_pose', 'marker'):
            assert f'/stewart/{cam}/{leaf}' in topics, sorted(topics)
    for name in ('/stewart/pose', '/stewart/leg_lengths', '/stewart/ground_truth/pose',
                 '/stewart/ground_truth/leg_lengths', '/diagnostics', '/clock'):
        assert topics[name]['message_count'] > 0, name
    image_qos = topics['/stewart/camera_a/image_raw']['topic_metadata']['offered_qos_profiles']
    pose_qos = topics['/stewart/camera_a/camera_pose']['topic_metadata']['offered_qos_profiles']
    assert image_qos[0]['reliability'] == 'best_effort'
    assert pose_qos[0]['durability'] == 'transient_local'

    with open(bag / 'session.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        by_topic = {c.topic: c for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        for name, t in topics.items():
            channel = by_topic[name]
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert schema.name == t['topic_metadata']['type']
            assert 'offered_qos_profiles' in channel.metadata
            assert counts.get(channel.id, 0) == t['message_count'], name
        image_schema = summary.schemas[by_topic['/stewart/camera_a/image_raw'].schema_id]
        assert image_schema.name == 'sensor_msgs/msg/Image'
        assert b'uint8[] data' in image_schema.data
    info = read_topic(bag, '/stewart/camera_a/camera_info', CameraInfo)[-1][1]
    assert (info.width, info.height) == (320, 240)
    assert np.allclose(np.reshape(info.k, (3, 3)),
                       nominal_cameras(load_platform(), 320, 240)['camera_a'].k)
    progress = [line for line in out.splitlines() if line.startswith('record: ')]
    assert len(progress) >= SESSION_S - 2
    assert ' messages, ' in progress[-2] and ' MB, ' in progress[-2] and ' s recorded' in \
        progress[-2]


def replay_recorded(tmp_path, bag_params, duration_s, output, topics):
    """Replay a bag through ``pipeline --no-sim`` (backend bag with ``bag_params``) while
    ``record`` writes ``topics`` to ``output``; the pipeline's stderr and the replay's
    timeline, which the cameras log once."""
    params = tmp_path / 'replay.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'backend': 'bag', 'bag': bag_params}}}))
    rec = start(module('record', '--output', str(output), '--quiet', *topics))
    try:
        pipe = subprocess.run(module('pipeline', '--no-sim', '--quiet', '--duration',
                                     str(duration_s), '--ros-args', '--params-file',
                                     str(params)),
                              cwd=ROOT, capture_output=True, text=True, timeout=240)
        assert pipe.returncode == 0, exit_report(pipe.stderr, 2000)
    finally:
        rc, _, err = stop(rec, signal.SIGTERM)
    assert rc == 0, exit_report(err, 2000)
    logged = set(re.findall(r'recorded stamp (\d+) ns -> (\d+) ns', pipe.stderr))
    assert len(logged) == 1, pipe.stderr[-2000:]
    origin, start_ns = (int(v) for v in logged.pop())
    return pipe.stderr, ReplayTimeline(origin, start_ns, bag_params.get('replay_rate', 1.0))


def recorded_sets(bag):
    """Recorded image stamps per camera and the number of frame sets the session holds."""
    stamps = {c: [stamp_ns(m.header) for _, m in
                  read_topic(bag, f'/stewart/{c}/image_raw', Image)] for c in CAMERAS}
    if FREE_RUNNING:
        sets = min(len(s) for s in stamps.values())
    else:
        sets = len(set.intersection(*(set(s) for s in stamps.values())))
    return stamps, sets


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replay_through_the_pipeline_gives_the_recorded_leg_lengths(session, tmp_path, rate):
    bag, _ = session
    stamps, sets = recorded_sets(bag)
    assert sets >= 20, f'only {sets} frame sets recorded'
    truth = {stamp_ns(m.header): np.array(m.position) for _, m in
             read_topic(bag, '/stewart/ground_truth/leg_lengths', JointState)}
    span_s = (max(max(s) for s in stamps.values()) - min(min(s) for s in stamps.values())) / 1e9
    # A lead time long enough for the whole graph to start on a loaded machine: frames the
    # replay finds more than 0.25 s overdue are skipped, which the coverage checks would count.
    lead_s = 4.0
    replayed = tmp_path / 'replayed'
    stderr, timeline = replay_recorded(
        tmp_path, {'path': str(bag), 'replay_rate': rate, 'replay_delay_s': lead_s},
        span_s / rate + lead_s + 3.0, replayed,
        ['leg_lengths', 'pose', *[f'{c}/{t}' for c in CAMERAS for t in ('camera_info', 'marker')]])
    # The cameras log one timeline; it maps every replayed stamp onto a recorded one (exactly
    # at 1x, to the ns at 2x).
    every = np.array(sorted(set().union(*stamps.values())))

    def recorded_stamp(replay_ns):
        guess = timeline.recorded_ns(replay_ns)
        nearest = int(every[np.argmin(np.abs(every - guess))])
        assert abs(nearest - guess) <= (0 if rate == 1.0 else 1), (guess, nearest)
        return nearest

    for cam in CAMERAS:
        infos = [stamp_ns(m.header) for _, m in
                 read_topic(replayed, f'/stewart/{cam}/camera_info', CameraInfo)]
        got = {recorded_stamp(s) for s in infos}
        assert got <= set(stamps[cam]) and len(got) >= 0.95 * len(stamps[cam]), cam

    legs = [(recorded_stamp(stamp_ns(m.header)), np.array(m.position))
            for _, m in read_topic(replayed, '/stewart/leg_lengths', JointState)]
    # At 2x the detector must keep up with 60 images/s; on the loaded two-core test machine it
    # fused 80 % of the sets (latest-value QoS drops the rest), on a quiet one nearly all.
    coverage = 0.95 if rate == 1.0 else 0.5
    if len(legs) < coverage * sets:    # say where the sets were lost
        from geometry_msgs.msg import PolygonStamped, PoseStamped
        markers = {c: len(read_topic(replayed, f'/stewart/{c}/marker', PolygonStamped))
                   for c in CAMERAS}
        poses = len(read_topic(replayed, '/stewart/pose', PoseStamped))
        pytest.fail(f'{len(legs)} leg lengths for {sets} frame sets (markers {markers}, '
                    f'poses {poses}); estimator: {stderr[-1500:]}')
    if FREE_RUNNING:
        # The truth between its recorded samples; a leg length stamped before the first one
        # the recorder caught (it subscribes as topics appear) or after the last is not judged
        # (np.interp would hold the end value there).
        keys = np.array(sorted(truth))
        table = np.array([truth[k] for k in keys])
        judged = [(s, lg) for s, lg in legs if keys[0] <= s <= keys[-1]]
        assert len(judged) >= 0.8 * len(legs), f'truth spans {len(judged)} of {len(legs)}'
        errors = [lg - np.array([np.interp(s, keys, table[:, i]) for i in range(6)])
                  for s, lg in judged]
    else:
        # (a truth message the recorder lost under load leaves its set unjudged)
        errors = [lg - truth[s] for s, lg in legs if s in truth]
        assert len(errors) >= 0.9 * len(legs), f'truth for {len(errors)} of {len(legs)}'
    rms_mm = 1e3 * float(np.sqrt(np.mean(np.square(errors))))
    live = {stamp_ns(m.header): np.array(m.position) for _, m in
            read_topic(bag, '/stewart/leg_lengths', JointState)}
    same = {s: np.abs(lg - live[s]).max() for s, lg in legs if s in live}
    diffs = list(same.values())
    # Bit-identical images give the live session's leg lengths again (up to the detector's
    # tracking state, which differs where the live run dropped a frame, and, with free-running
    # cameras, the skew compensation's motion window, which the replay starts afresh: its
    # first sets are fitted over three sets where the live run had eight, tens of micrometres
    # apart; after that each joint fit starts from the fit before it, and its flattest
    # directions (the jerk) stop converging at slightly different points: a fraction of a
    # micrometre).
    agree_m = 1e-6 if FREE_RUNNING else 1e-9
    # Compared: the sets both runs fused. An overloaded machine makes the live session refuse
    # sets (markers past max_age in sim time, a WARN on /diagnostics; seen with a busy loop
    # beside the suite: 37 of 132), which the replay, rendering nothing, fuses.
    assert len(diffs) >= max(20, 0.5 * min(len(legs), len(live))), (len(diffs), len(live))
    # Settled: a set that both runs fused together with the MOTION sets before it (in the
    # order of every set either fused), so both motion windows held the same sets; after a
    # set one run dropped, the windows differ for a while, as at the start.
    motion = WINDOW_SETS if FREE_RUNNING else 0
    order = sorted(set(live) | {s for s, _ in legs})
    settled = [same[s] for k, s in enumerate(order)
               if k >= motion and all(p in same for p in order[k - motion:k + 1])]
    assert len(settled) >= 10, (len(settled), len(diffs))
    assert np.median(settled) <= agree_m, settled
    assert max(diffs) <= 2e-4 and max(settled) <= 5e-5, diffs
    assert rms_mm <= 0.05, f'{rms_mm:.4f} mm RMS against the recorded ground truth'


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replay_keeps_the_recorded_timing(session, ros_context, rate):
    """Replayed frames of one camera arrive at the recorded intervals divided by the rate
    (interval error: median <= 5 ms, 90th percentile <= 30 ms; arrival after the frame's
    replay stamp: median <= 10 ms), and are stamped on the replay timeline to the ns."""
    from stewart_vision.ros.camera import CameraNode
    from rclpy.node import Node
    bag, _ = session
    stamps, _ = recorded_sets(bag)
    recorded = stamps['camera_b']
    origin = min(min(s) for s in stamps.values())
    start_s = time.time() + 2.0
    cam = CameraNode(camera_name='camera_b', context=ros_context, parameter_overrides=[
        Parameter('camera_name', value='camera_b'), Parameter('backend', value='bag'),
        Parameter('bag.path', value=str(bag)), Parameter('bag.replay_rate', value=rate),
        Parameter('bag.replay_start_s', value=start_s)])
    probe = Node('timing_probe', context=ros_context)
    got = []
    probe.create_subscription(Image, '/stewart/camera_b/image_raw',
                              lambda m: got.append((time.time_ns(), stamp_ns(m.header))),
                              SENSOR_QOS)
    spin = Spinner(ros_context, [cam, probe])
    try:
        span = (recorded[-1] - origin) / 1e9 / rate
        spin.wait_for(lambda: len(got) >= len(recorded), 2.0 + span + 5.0)
    finally:
        spin.stop()
    assert len(got) >= 0.9 * len(recorded), f'{len(got)} of {len(recorded)} frames'
    timeline = ReplayTimeline(origin, int(start_s * 1e9), rate)
    by_stamp = {timeline.replay_ns(s): s for s in recorded}
    assert all(s in by_stamp for _, s in got)      # stamps on the replay timeline, to the ns
    arrival = np.array([a for a, _ in got], float)
    expected = np.array([by_stamp[s] for _, s in got], float) / rate
    error_ms = (np.diff(arrival) - np.diff(expected)) / 1e6
    late_ms = (arrival - np.array([s for _, s in got], float)) / 1e6
    # Tolerances for a loaded two-core machine; on a quiet one all of these are ~1-3 ms.
    assert np.percentile(np.abs(error_ms), 50) <= 5.0, error_ms
    assert np.percentile(np.abs(error_ms), 90) <= 30.0, error_ms
    assert 0.0 <= np.percentile(late_ms, 50) <= 10.0, late_ms


def test_record_stops_after_its_duration_and_a_bag_without_the_camera_is_one_line(tmp_path):
    bag = tmp_path / 'empty'
    proc = subprocess.run(module('record', '--output', str(bag), '--duration', '1.5',
                                 '/stewart/no_such_topic'),
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert (bag / 'metadata.yaml').is_file()
    for path, message in ((bag, 'has no images of camera_a'),
                          (tmp_path / 'missing', 'does not exist'),
                          (tmp_path, 'cannot read bag')):
        cam = subprocess.run(module('camera', '--ros-args', '-p', 'backend:=bag',
                                    '-p', f'bag.path:={path}'),
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert cam.returncode == 2, cam.stderr
        assert message in cam.stderr and 'Traceback' not in cam.stderr + cam.stdout
        assert len(cam.stderr.strip().splitlines()) == 1, cam.stderr
    # The pipeline stops the same way (its first camera cannot open the bag).
    pipe = subprocess.run(module('pipeline', '--no-sim', '--ros-args', '-p', 'backend:=bag',
                                 '-p', f'bag.path:={tmp_path / "missing"}'),
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert pipe.returncode == 2 and 'does not exist' in pipe.stderr, pipe.stderr
    assert 'Traceback' not in pipe.stderr + pipe.stdout


def test_a_killed_recorder_leaves_a_readable_bag_that_record_repairs(ros_context, tmp_path):
    from rclpy.node import Node
    from stewart_vision.ros.qos import RESULT_QOS
    node = Node('legs_source', namespace='/stewart', context=ros_context)
    pub = node.create_publisher(JointState, 'leg_lengths', RESULT_QOS)
    sent = [0]

    def publish():
        sent[0] += 1
        pub.publish(JointState(name=['leg_1'], position=[float(sent[0])]))
    node.create_timer(0.02, publish)
    spin = Spinner(ros_context, [node])
    bag = tmp_path / 'killed'
    rec = start(module('record', '--output', str(bag), 'leg_lengths'))
    try:
        lines = []
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            line = rec.stdout.readline()
            lines.append(line)
            if line.startswith('record: ') and int(line.split()[1]) >= 100:
                break
        rec.send_signal(signal.SIGKILL)
        rec.communicate(timeout=10)
    finally:
        spin.stop()
    flushed = int(lines[-1].split()[1])
    assert flushed >= 100, lines
    assert not (bag / 'metadata.yaml').exists()

    # The .mcap alone: the mcap library's streaming reader gets every flushed message.
    values = []
    with open(bag / 'killed.mcap', 'rb') as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                assert channel.topic == '/stewart/leg_lengths'
                values.append(deserialize_message(message.data, JointState).position[0])
        except Exception:  # noqa: BLE001 - the record cut short by the kill
            pass
    assert len(values) >= flushed
    assert values == [values[0] + i for i in range(len(values))]   # none lost or reordered

    # Replay refuses it with one line pointing at the repair; record --repair completes it.
    cam = subprocess.run(module('camera', '--ros-args', '-p', 'backend:=bag',
                                '-p', f'bag.path:={bag}'),
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert cam.returncode == 2 and 'record --repair' in cam.stderr, cam.stderr
    fix = subprocess.run(module('record', '--repair', str(bag)), cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert fix.returncode == 0, fix.stderr
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(values)
    repaired = [m.position[0] for _, m in read_topic(bag, '/stewart/leg_lengths', JointState)]
    assert repaired == values


def test_replay_timeline_is_one_offset_at_1x_and_scaled_at_2x():
    t = ReplayTimeline(origin_ns=5_000_000_000, start_ns=1_800_000_000_000_000_000)
    assert t.replay_ns(5_000_000_000) == 1_800_000_000_000_000_000
    assert t.replay_ns(5_123_456_789) - t.replay_ns(5_000_000_001) == 123_456_788
    assert t.recorded_ns(t.replay_ns(7_654_321_987)) == 7_654_321_987
    fast = ReplayTimeline(5_000_000_000, 10, rate=2.0)
    assert fast.replay_ns(6_000_000_000) == 10 + 500_000_000
    with pytest.raises(ValueError, match='rate'):
        ReplayTimeline(0, 0, rate=0.0)


def test_a_compressed_recording_replays_through_the_pipeline_to_the_recorded_truth(tmp_path):
    """``record --compressed`` of a short triggered session (the cameras publish
    image_raw/compressed, JPEG at compressed.jpeg_quality, encoded because record subscribes
    it; record writes it as published), replayed by ``pipeline --no-sim`` (the bag source
    decodes them): the leg lengths at the recorded truth."""
    from sensor_msgs.msg import CompressedImage
    from stewart_vision.recording.image_codec import decode
    bag = tmp_path / 'compressed'
    rec = start(module('record', '--output', str(bag), '--compressed'))
    try:
        # 8 s, so that the sets a loaded machine loses at the start of the replay (the graph
        # connecting) stay a small part of the session.
        pipe = subprocess.run(module('pipeline', '--duration', '8', '--quiet', '--ros-args',
                                     *SMALL, '-p', 'compressed.jpeg_quality:=90'),
                              cwd=ROOT, capture_output=True, text=True, timeout=240)
        assert pipe.returncode == 0, exit_report(pipe.stderr, 2000)
    finally:
        rc, out, err = stop(rec)
    assert rc == 0, exit_report(err, 2000)
    assert 'images encoded as JPEG here' not in out, out[-500:]   # the cameras' own
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t['topic_metadata']['type']
              for t in meta['topics_with_message_count']}
    for cam in CAMERAS:
        assert topics[f'/stewart/{cam}/image_raw/compressed'] == \
            'sensor_msgs/msg/CompressedImage'
        assert f'/stewart/{cam}/image_raw' not in topics
    frames = read_topic(bag, '/stewart/camera_a/image_raw/compressed', CompressedImage)
    assert len(frames) >= 15 and frames[0][1].format == 'rgb8; jpeg compressed bgr8'
    assert decode(frames[0][1].format, frames[0][1].data).shape == (240, 320, 3)
    truth = {stamp_ns(m.header): np.array(m.position) for _, m in
             read_topic(bag, '/stewart/ground_truth/leg_lengths', JointState)}

    replayed = tmp_path / 'replayed'
    span_s = (stamp_ns(frames[-1][1].header) - stamp_ns(frames[0][1].header)) / 1e9
    _, timeline = replay_recorded(tmp_path, {'path': str(bag)}, span_s + 8.0, replayed,
                                  ['leg_lengths'])
    msgs = [m for _, m in read_topic(replayed, '/stewart/leg_lengths', JointState)]
    legs = [(timeline.recorded_ns(stamp_ns(m.header)), np.array(m.position)) for m in msgs]
    errors = [lg - truth[s] for s, lg in legs if s in truth]
    assert len(errors) >= 0.8 * len(frames), (len(errors), len(legs), len(frames))
    # A set has leg velocities once the motion window holds three sets: not the first two
    # (which the recorder, connecting while the replay starts, may miss), nor the two after
    # a window restart; every other set has all six.
    sizes = [len(m.velocity) for m in msgs]
    assert set(sizes) <= {0, 6} and sizes.count(6) >= 0.8 * len(sizes), sizes
    rms_mm = 1e3 * float(np.sqrt(np.mean(np.square(errors))))
    max_mm = 1e3 * float(np.abs(errors).max())
    print(f'compressed replay: {len(errors)} legs, RMS {rms_mm:.4f} mm, max {max_mm:.4f} mm')
    assert rms_mm <= COMPRESSED_RMS_MM and max_mm <= COMPRESSED_MAX_MM, (rms_mm, max_mm)


def test_a_published_compressed_topic_is_recorded_as_published_and_replays_decoded(
        ros_context, tmp_path):
    """``record --compressed`` prefers a published ``image_raw/compressed`` to encoding the raw
    images (both are published here): the bag holds the publisher's bytes; BagSource gives
    each frame as the rgb8 Image it decodes to (PNG: the exact array) and skips, counting, the
    frame that does not decode."""
    from rclpy.node import Node
    from sensor_msgs.msg import CompressedImage
    from std_msgs.msg import Header
    from stewart_vision.camera.rig import nominal_cameras
    from stewart_vision.detection.synthetic import render_marker
    from stewart_vision.recording.replay import BagSource
    from stewart_vision.ros.conversions import (camera_info_msg, encode_compressed,
                                                image_to_msg, msg_to_image, ns_to_stamp)
    image = render_marker(160, 120, [[50.2, 30.1], [110.7, 35.3], [105.4, 90.9], [45.6, 85.2]])
    model = nominal_cameras(load_platform(), 160, 120)['camera_a']
    node = Node('compressed_source', namespace='/stewart', context=ros_context)
    comp = node.create_publisher(CompressedImage, 'camera_a/image_raw/compressed', SENSOR_QOS)
    raw = node.create_publisher(Image, 'camera_a/image_raw', SENSOR_QOS)
    info = node.create_publisher(CameraInfo, 'camera_a/camera_info', SENSOR_QOS)
    sent = [0]

    def publish():
        sent[0] += 1
        header = Header(stamp=ns_to_stamp(10**9 + sent[0] * 10**8),
                        frame_id='camera_a_optical_frame')
        msg = encode_compressed(image, header, 'png')
        if sent[0] % 5 == 0:
            msg.data = b'not a png'
        comp.publish(msg)
        raw.publish(image_to_msg(image, header))
        info.publish(camera_info_msg(model, header))
    node.create_timer(0.1, publish)
    spin = Spinner(ros_context, [node])
    bag = tmp_path / 'published'
    try:
        # 6 s: record's own start (imports, discovery) takes seconds on a loaded machine.
        rec = subprocess.run(module('record', '--output', str(bag), '--compressed',
                                    '--duration', '6', 'camera_a/image_raw',
                                    'camera_a/camera_info'),
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        spin.stop()
    assert rec.returncode == 0, rec.stderr
    assert 'encoded as JPEG here' not in rec.stdout
    recorded = read_topic(bag, '/stewart/camera_a/image_raw/compressed', CompressedImage)
    assert len(recorded) >= 10 and all('png' in m.format for _, m in recorded)
    source = BagSource(bag, 'camera_a')
    try:
        frames = list(source.frames())
        bad = sum(1 for _, m in recorded if bytes(m.data) == b'not a png')
        assert bad >= 1 and source.undecodable == bad
        assert len(frames) == len(recorded) - bad
        for frame in frames:
            decoded = deserialize_message(frame.image_cdr, Image)
            assert decoded.encoding == 'rgb8' and stamp_ns(decoded.header) == frame.stamp_ns
            assert np.array_equal(msg_to_image(decoded), image)
    finally:
        source.close()
