"""NodeThreads, the threading model of ``pipeline``: stopping it while callbacks are in flight.

The fault (CI, test_bags' session; reproduced locally under load): ``pipeline --duration`` ended
with "node marker_detector stopped: InvalidHandle('cannot use Destroyable because destruction
was requested')" and exit code 1. rclpy's ``Executor.shutdown`` (Jazzy) does not wait for the
callback in flight, as its docstring says it does: it destroys the executor's guard condition
at once, and the in-flight handler's next ``gc.trigger()`` raises. Here a callback group that
is slow to begin execution holds every handler in that window, so each stop lands in it.
"""

import threading
import time

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node

from stewart_vision.ros.spinning import NodeThreads


class SlowToBegin(MutuallyExclusiveCallbackGroup):
    """A callback group whose handlers wait 50 ms between being made and taking their work:
    the window in which a shutdown from another thread destroyed the executor's guard."""

    def beginning_execution(self, entity) -> bool:
        time.sleep(0.05)
        return super().beginning_execution(entity)


def test_stopping_while_a_handler_is_in_flight_is_no_error(ros_context):
    for round_ in range(3):
        nodes = [Node(f'busy_{round_}_{i}', context=ros_context) for i in range(2)]
        for node in nodes:
            node.create_timer(0.001, lambda: None, callback_group=SlowToBegin())
        spin = NodeThreads(nodes, ros_context)
        time.sleep(0.2)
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
        spin.stop_node(0)
        a = ticks['a']
        b = ticks['b']
        time.sleep(0.3)
        assert ticks['a'] == a and ticks['b'] > b + 10      # only the first one stopped
        assert spin.alive() is False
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
    release = threading.Event()
    node = Node('stuck', context=ros_context)
    pub = node.create_publisher(__import__('std_msgs.msg', fromlist=['Empty']).Empty, 'x', 1)
    published = []

    def stuck():
        if release.wait(10.0):
            pub.publish(type(pub.msg_type())())   # its node must still be there
            published.append(True)

    node.create_timer(0.01, stuck)
    spin = NodeThreads([node], ros_context)
    time.sleep(0.1)
    t0 = time.monotonic()
    spin.stop(timeout_s=0.5)
    assert time.monotonic() - t0 < 2.0
    assert 'did not stop within 0.5 s' in capsys.readouterr().err
    release.set()
    spin.threads[0].join(2.0)
    assert published == [True] and spin.errors == []
    node.destroy_node()
