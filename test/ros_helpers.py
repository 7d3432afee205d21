"""Spinning helpers for node tests."""

import threading
import time

from rclpy.executors import SingleThreadedExecutor


class Spinner:
    """Spins each node on its own executor thread (as the pipeline does) until stopped."""

    def __init__(self, context, nodes):
        self.nodes = list(nodes)
        self.executors, self.threads = [], []
        for n in self.nodes:
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(n)
            self.executors.append(ex)
            self.threads.append(threading.Thread(target=ex.spin, daemon=True))
        for t in self.threads:
            t.start()

    def wait_for(self, predicate, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return predicate()

    def stop(self):
        for ex in self.executors:
            ex.shutdown(timeout_sec=2.0)
        for t in self.threads:
            t.join(timeout=2.0)
        for n in self.nodes:
            n.destroy_node()
