"""NodeThreads, the threading model of ``pipeline``: stopping it while callbacks are in flight.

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
from std_msgs.msg import Empty

from stewart_vision.ros.spinning import NodeThreads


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


def test_stopping_while_a_handler_is_in_flight_is_no_error(ros_context):
    for round_ in range(3):
        nodes = [Node(f'busy_{round_}_{i}', context=ros_context) for i in range(2)]
        groups = [SlowToBegin() for _ in nodes]
        for node, group in zip(nodes, groups):
            node.create_timer(0.001, lambda: None, callback_group=group)
        spin = NodeThreads(nodes, ros_context)
        assert all(g.begun.wait(5.0) for g in groups)    # handlers are in flight from now on
        time.sleep(0.02)
        spin.stop()
        assert spin.errors == [], spin.errors
        assert not any(t.is_alive() for t in spin.threads)


def test_a_node_can_be_stopped_alone_and_spun_again(ros_context):
    ticks = {'a': 0, 'b': 0}
    nodes = [Node(f'one_{k}', context=ros_context) for k in ticks]
    for k, node in zip(ticks, nodes):
        node.create_timer(0.01, lambda k=k: ticks.__setitem__(k, ticks[k] + 1))
    spin = NodeThreads(nodes, ros_context)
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


def test_a_callback_that_outlasts_the_stop_is_left_running_not_destroyed_under_it(
        ros_context, capsys):
    """A callback still running at the stop's deadline keeps its node (destroying the node
    under it would fail the callback with InvalidHandle); stop says so and returns."""
    started, release = threading.Event(), threading.Event()
    node = Node('stuck', context=ros_context)
    pub = node.create_publisher(Empty, 'x', 1)
    published = []

    def stuck():
        started.set()
        if release.wait(10.0) and not published:
            pub.publish(Empty())        # its node must still be there
            published.append(True)

    node.create_timer(0.01, stuck)
    spin = NodeThreads([node], ros_context)
    assert started.wait(5.0)
    t0 = time.monotonic()
    spin.stop(timeout_s=0.5)
    assert time.monotonic() - t0 < 2.0
    assert 'did not stop within 0.5 s' in capsys.readouterr().err
    release.set()
    spin.threads[0].join(2.0)
    assert published == [True] and spin.errors == []
    node.destroy_node()
