"""NodeThreads, the threading model of ``pipeline``: stopping it while callbacks are in flight,
with either executor, and in-process delivery on the EventsExecutor (no guard conditions).

The fault (CI, test_bags' session; reproduced locally under load): ``pipeline --duration`` ended
with "node camera_a stopped: InvalidHandle('cannot use Destroyable because destruction was
requested')" and exit code 1 (in marker_detector when reproduced here). rclpy's
``Executor.shutdown`` (Jazzy) does not wait for the callback in flight, although its docstring
says it does: it destroys the executor's guard condition at once, and the in-flight handler's
next ``gc.trigger()`` raises. Here a callback group that is slow to begin execution holds
every handler in that window, so each stop lands in it.
"""

import threading
import time

import pytest
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Empty, Header

from stewart_vision.ros import intra_process, topics
from stewart_vision.ros.conversions import ns_to_stamp, stamp_to_ns
from stewart_vision.ros.qos import RESULT_QOS
from stewart_vision.ros.spinning import EXECUTORS, NodeThreads, executor_kind


class SlowToBegin(MutuallyExclusiveCallbackGroup):
    """A callback group whose handlers wait 50 ms between being made and taking their work:
    the window in which a shutdown from another thread destroyed the executor's guard."""

    def __init__(self):
        super().__init__()
        self.begun = threading.Event()

    def beginning_execution(self, entity) -> bool:
        self.begun.set()
        time.sleep(0.05)
        return super().beginning_execution(entity)


@pytest.mark.parametrize('executor', EXECUTORS)
def test_stopping_while_a_handler_is_in_flight_is_no_error(ros_context, executor):
    for round_ in range(3):
        nodes = [Node(f'busy_{round_}_{i}', context=ros_context) for i in range(2)]
        groups = [SlowToBegin() for _ in nodes]
        for node, group in zip(nodes, groups):
            node.create_timer(0.001, lambda: None, callback_group=group)
        spin = NodeThreads(nodes, ros_context, executor)
        if executor == 'single':        # (the EventsExecutor ignores callback groups)
            assert all(g.begun.wait(5.0) for g in groups)    # handlers are in flight from now
        time.sleep(0.02)
        spin.stop()
        assert spin.errors == [], spin.errors
        assert not any(t.is_alive() for t in spin.threads)


@pytest.mark.parametrize('executor', EXECUTORS)
def test_a_node_can_be_stopped_alone_and_spun_again(ros_context, executor):
    ticks = {'a': 0, 'b': 0}
    nodes = [Node(f'one_{k}_{executor}', context=ros_context) for k in ticks]
    for k, node in zip(ticks, nodes):
        node.create_timer(0.01, lambda k=k: ticks.__setitem__(k, ticks[k] + 1))
    spin = NodeThreads(nodes, ros_context, executor)
    try:
        assert spin.wait_for(lambda: min(ticks.values()) >= 5, 5.0)
        assert spin.stop_node(0)
        a = ticks['a']
        b = ticks['b']
        assert spin.wait_for(lambda: ticks['b'] > b + 10, 5.0)
        assert ticks['a'] == a                             # only the first one stopped
        assert spin.alive() is False
        spin.start_node(0)
        with pytest.raises(RuntimeError, match='still spins'):
            spin.start_node(0)
        assert spin.wait_for(lambda: ticks['a'] > a + 5, 5.0)
        assert spin.alive()
    finally:
        spin.stop()
    assert spin.errors == []


def test_a_stopped_nodes_events_executor_is_given_no_more_tasks(ros_context):
    """A task queued on an executor whose thread has ended would never run and never be
    freed: after stop_node the hub's submitter for the node queues nothing; after start_node
    the new one does."""
    from stewart_vision.ros import intra_process
    node = Node('stopped_tasks', context=ros_context)
    spin = NodeThreads([node], ros_context, 'events')
    try:
        submit = intra_process.hub(ros_context)._submitters[node]
        assert submit(lambda: None) is not None
        assert spin.stop_node(0)
        assert submit(lambda: None) is None
        spin.start_node(0)
        assert intra_process.hub(ros_context)._submitters[node](lambda: None) is not None
    finally:
        spin.stop()
    assert spin.errors == []


def test_no_executor_is_shut_down_while_another_nodes_callback_still_runs(ros_context):
    """The executors are shut down only once every thread has ended (a teardown while other
    threads still publish and run callbacks is where rclpy's EventsExecutor once crashed at
    SIGINT). Before: each thread shut its own executor down as it left, while the others ran
    on. The SingleThreadedExecutor shows its state (``_is_shutdown``)."""
    started, release = threading.Event(), threading.Event()
    busy = Node('busy_at_stop', context=ros_context)
    idle = Node('idle_at_stop', context=ros_context)
    busy.create_timer(0.01, lambda: started.set() or release.wait(10.0))
    spin = NodeThreads([busy, idle], ros_context, 'single')
    idle_executor = spin._executors[1]
    assert started.wait(5.0)
    stopper = threading.Thread(target=lambda: spin.stop(timeout_s=30.0))  # (a loaded host)
    stopper.start()
    try:
        spin.threads[1].join(5.0)
        assert not spin.threads[1].is_alive()            # the idle node's thread has ended
        time.sleep(0.1)
        assert not idle_executor._is_shutdown            # not while busy's callback runs
    finally:
        release.set()
        stopper.join(30.0)
    assert idle_executor._is_shutdown and spin.errors == []


@pytest.mark.parametrize('executor', EXECUTORS)
def test_a_callback_that_outlasts_the_stop_is_left_running_not_destroyed_under_it(
        ros_context, capsys, executor):
    """A callback still running at the stop's deadline keeps its node (destroying the node
    under it would fail the callback with InvalidHandle); stop says so and returns."""
    started, release = threading.Event(), threading.Event()
    node = Node(f'stuck_{executor}', context=ros_context)
    pub = node.create_publisher(Empty, 'x', 1)
    published = []

    def stuck():
        started.set()
        if release.wait(10.0) and not published:
            pub.publish(Empty())        # its node must still be there
            published.append(True)

    node.create_timer(0.01, stuck)
    spin = NodeThreads([node], ros_context, executor)
    assert started.wait(5.0)
    t0 = time.monotonic()
    spin.stop(timeout_s=0.5)
    assert time.monotonic() - t0 < 2.0
    assert 'did not stop within 0.5 s' in capsys.readouterr().err
    release.set()
    spin.threads[0].join(2.0)
    assert published == [True] and spin.errors == []
    node.destroy_node()


def test_the_executor_is_events_unless_chosen_otherwise(monkeypatch):
    monkeypatch.delenv('STEWART_VISION_EXECUTOR', raising=False)
    assert executor_kind() == 'events'
    monkeypatch.setenv('STEWART_VISION_EXECUTOR', 'single')
    assert executor_kind() == 'single'
    monkeypatch.setenv('STEWART_VISION_EXECUTOR', 'events')
    assert executor_kind('single') == 'single'          # the argument wins
    monkeypatch.setenv('STEWART_VISION_EXECUTOR', 'multi')
    with pytest.raises(ValueError, match='STEWART_VISION_EXECUTOR.*events, single'):
        executor_kind()


def _talker_and_listener(ros_context, name):
    talker = Node(f'talker_{name}', context=ros_context)
    listener = Node(f'listener_{name}', context=ros_context)
    pub = topics.publisher(talker, topics.LEGS, f'/{name}/legs', RESULT_QOS)
    return talker, listener, pub


def _legs(i):
    return topics.LegLengths(Header(stamp=ns_to_stamp(1_000_000_000 + i)), (), ())


@pytest.mark.parametrize('executor', EXECUTORS)
def test_every_in_process_item_is_delivered_in_order_by_either_executor(ros_context, executor):
    """The same hand-overs on both executors; on the EventsExecutor the listener has no guard
    condition (it would refuse the node) and is woken by tasks, its subscription made before
    the spinning began or while it spins."""
    talker, listener, pub = _talker_and_listener(ros_context, f'order_{executor}')
    deep = QoSProfile(depth=100, reliability=RESULT_QOS.reliability)   # nothing dropped
    got, later = [], []
    sub = topics.subscribe(listener, topics.LEGS, f'/order_{executor}/legs', deep,
                           lambda item: got.append(stamp_to_ns(item.header.stamp)))
    spin = NodeThreads([talker, listener], ros_context, executor)
    try:
        late = topics.subscribe(listener, topics.LEGS, f'/order_{executor}/legs', deep,
                                lambda item: later.append(stamp_to_ns(item.header.stamp)))
        if executor == 'events':
            assert list(listener.guards) == []
            assert sub.guard is None and late.guard is None
        else:
            assert sub.guard is not None
        for i in range(50):
            pub.publish(_legs(i))
            time.sleep(0.002)
        want = [1_000_000_000 + i for i in range(50)]
        done = spin.wait_for(lambda: len(got) == 50 and len(later) == 50, 5.0)
        assert done, (len(got), len(later))
        assert got == want and later == want
        assert sub.dropped == late.dropped == 0 and spin.errors == []
    finally:
        spin.stop()
    assert not any(t.is_alive() for t in spin.threads)


@pytest.mark.parametrize('executor', EXECUTORS)
def test_a_slow_listener_gets_the_newest_items_on_either_executor(ros_context, executor):
    """Latest values, not a backlog: while the callback is busy, the queue keeps the newest
    ``depth`` items and counts the rest as dropped."""
    talker, listener, pub = _talker_and_listener(ros_context, f'slow_{executor}')
    qos = QoSProfile(depth=2, reliability=RESULT_QOS.reliability,
                     durability=RESULT_QOS.durability)
    busy, release, got = threading.Event(), threading.Event(), []

    def callback(item):
        got.append(stamp_to_ns(item.header.stamp) - 1_000_000_000)
        if len(got) == 1:
            busy.set()
            release.wait(5.0)
    sub = topics.subscribe(listener, topics.LEGS, f'/slow_{executor}/legs', qos, callback)
    spin = NodeThreads([talker, listener], ros_context, executor)
    try:
        pub.publish(_legs(0))
        assert busy.wait(5.0)
        for i in range(1, 8):
            pub.publish(_legs(i))
        release.set()
        assert spin.wait_for(lambda: len(got) == 3, 5.0), got
        time.sleep(0.1)
        assert got == [0, 6, 7] and sub.dropped == 5
    finally:
        release.set()
        spin.stop()


def test_a_callback_error_on_the_events_executor_stops_its_thread_and_is_kept(
        ros_context, capsys):
    talker, listener, pub = _talker_and_listener(ros_context, 'error')

    def fails(item):
        raise RuntimeError('broken callback')
    topics.subscribe(listener, topics.LEGS, '/error/legs', RESULT_QOS, fails)
    spin = NodeThreads([talker, listener], ros_context, 'events')
    try:
        pub.publish(_legs(0))
        assert spin.wait_for(lambda: spin.errors, 5.0)
        assert 'broken callback' in spin.errors[0] and not spin.threads[1].is_alive()
        assert spin.threads[0].is_alive()
    finally:
        spin.stop()
    assert 'node listener_error stopped' in capsys.readouterr().err


@pytest.mark.parametrize('executor', EXECUTORS)
def test_a_wake_runs_its_callback_on_the_nodes_thread_on_either_executor(ros_context,
                                                                         executor):
    """Hub.wake (a capture thread's new frame): made before the spinning begins, triggered
    from another thread, the callback runs on the node's own thread."""
    node = Node(f'woken_{executor}', context=ros_context)
    ran = []
    wake = intra_process.hub(ros_context).wake(
        node, lambda: ran.append(threading.current_thread().name))
    spin = NodeThreads([node], ros_context, executor)
    try:
        assert (wake.guard is None) == (executor == 'events')
        assert (list(node.guards) == []) == (executor == 'events')
        trigger = threading.Thread(target=lambda: [wake.trigger() or time.sleep(0.01)
                                                   for _ in range(3)])
        trigger.start()
        trigger.join()
        assert spin.wait_for(lambda: len(ran) == 3, 5.0), ran
        assert ran == [node.get_name()] * 3 and spin.errors == []
    finally:
        spin.stop()
