"""Each node on an executor thread of its own: the pipeline's threading model, in one place.

:class:`NodeThreads` is what ``pipeline``, the benchmarks' graphs and the node tests run: one
SingleThreadedExecutor per node (so a slow callback of one node never delays another's), each
spinning on a daemon thread named after its node. A shutdown (a signal, the end of a run) ends
a thread quietly; any other error while the context is up is printed once and kept in
``errors``, so the caller can stop and report it. :meth:`NodeThreads.stop` shuts the
executors down, joins the threads and destroys the nodes, in that order.
"""

from __future__ import annotations

import os
import sys
import threading
import time


class NodeThreads:
    """Spins ``nodes`` on executor threads of their own (see the module doc)."""

    def __init__(self, nodes, context=None):
        from rclpy.executors import SingleThreadedExecutor
        self.nodes = list(nodes)
        self.errors: list[str] = []
        self.executors, self.threads = [], []
        for node in self.nodes:
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(node)
            self.executors.append(ex)
            self.threads.append(threading.Thread(target=self._spin, args=(ex, node.get_name()),
                                                 name=node.get_name(), daemon=True))
        for t in self.threads:
            t.start()

    def _spin(self, executor, name: str) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001 - reported, and the caller stops
            if executor.context.ok():
                self.errors.append(f'{name}: {exc!r}')
                print(f'[ERROR] node {name} stopped: {exc!r}', file=sys.stderr, flush=True)
                if os.environ.get('STEWART_VISION_DEBUG'):
                    import traceback
                    traceback.print_exc()

    def alive(self) -> bool:
        """Every node's thread still spins."""
        return all(t.is_alive() for t in self.threads)

    def wait_for(self, predicate, timeout_s: float) -> bool:
        """Poll ``predicate`` every 20 ms until it holds or ``timeout_s`` passed."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return bool(predicate())

    def stop(self) -> None:
        """Shut the executors down, join their threads, destroy the nodes (an error of a node
        whose context is already gone is ignored)."""
        for ex in self.executors:
            ex.shutdown(timeout_sec=2.0)
        for t in self.threads:
            t.join(timeout=2.0)
        for node in self.nodes:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - the context may already be gone
                pass
