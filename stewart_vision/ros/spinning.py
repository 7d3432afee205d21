"""Each node on an executor thread of its own: the pipeline's threading model, in one place.

:class:`NodeThreads` is what ``pipeline``, the benchmarks' graphs and the node tests run: one
executor per node (so a slow callback of one node never delays another's), each spinning on a
daemon thread named after its node. A shutdown (a signal, the end of a run) ends a thread
quietly; any other error while the context is up is printed once and kept in ``errors``, so
the caller can stop and report it.

The executor (``executor=``, else ``STEWART_VISION_EXECUTOR``, else ``events``; why:
docs/design/executors.md):

* ``events``: rclpy's EventsExecutor (``rclpy.experimental``, C++): each subscription and
  timer calls back from its own event, so a wake costs no wait set built in Python. It has
  no guard conditions: the in-process hub wakes the node with a task on it instead
  (:meth:`~stewart_vision.ros.intra_process.Hub.wake_with`), and a node given to it must
  have no guard condition of its own. It ignores callback groups (one thread per node
  needs none).
* ``single``: rclpy's SingleThreadedExecutor, which rebuilds its wait set from every entity
  of the node, in Python, on each wake.

Stopping: rclpy's ``Executor.shutdown`` (Jazzy) does not wait for the callback in flight,
although its docstring says it does: it destroys the executor's guard condition at once, and
a handler already made then fails with ``InvalidHandle`` (CI saw ``pipeline`` exit 1 so). So
no executor is shut down while its thread spins. :meth:`NodeThreads.stop` sets each thread's
stop flag and wakes its executor (a guard condition of the thread's node, or with ``events``
a task on the executor); the thread leaves its loop after the callback in flight. Once every
thread has ended (or the deadline passed), the stopping thread shuts the executors of the
ended threads down one after another, while none of their callbacks runs any more, and then
destroys their nodes. A thread of a node's own (a capture, a bag player) may still hand items
over until its node is destroyed: a task given to an executor and its shutdown take one lock,
so such a task is either queued before the shutdown or not given at all. A callback still
running at the deadline keeps its executor and node (and stop says so), since destroying a
node under a running callback fails that callback.
"""

from __future__ import annotations

import os
import sys
import threading
import time

STOP_TIMEOUT_S = 5.0    # how long stop() waits for the callbacks in flight, all threads together
EXECUTOR_ENV = 'STEWART_VISION_EXECUTOR'
EXECUTORS = ('events', 'single')
# events: 0.2-0.4 ms less a hop between nodes (docs/design/executors.md). The one crash at
# SIGINT it was once seen in has not come back since the executors are shut down only after
# every thread has ended (_shutdown_executor): 'single' stays a choice, not the default.
DEFAULT_EXECUTOR = 'events'
# The EventsExecutor's spin_once always gets a timeout: in rclpy 7.1.5 one without a timeout
# never returns, and a create_task from another thread meanwhile hangs that thread.
EVENTS_POLL_S = 1.0


def executor_kind(kind: str | None = None) -> str:
    """``kind``, else ``$STEWART_VISION_EXECUTOR``, else :data:`DEFAULT_EXECUTOR`; ValueError
    naming the choices for another value."""
    chosen = kind or os.environ.get(EXECUTOR_ENV, '') or DEFAULT_EXECUTOR
    if chosen not in EXECUTORS:
        where = 'executor' if kind else EXECUTOR_ENV
        raise ValueError(f'{where}={chosen!r}: choose one of {", ".join(EXECUTORS)}')
    return chosen


def _noop() -> None:
    pass


def _events_executor(context):
    """rclpy's EventsExecutor on ``context``. Its constructor enables faulthandler on
    sys.stderr, which fails where that has no file descriptor (a captured stream): the
    process's own stderr is used then."""
    from rclpy.experimental import EventsExecutor
    try:
        sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        saved, sys.stderr = sys.stderr, sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    return EventsExecutor(context=context)


class NodeThreads:
    """Spins ``nodes`` on executor threads of their own (see the module doc); ``executor``:
    ``events`` or ``single`` (default: :func:`executor_kind`)."""

    def __init__(self, nodes, context=None, executor: str | None = None):
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
        self.nodes = list(nodes)
        self.context = context
        self.executor = executor_kind(executor)
        self.errors: list[str] = []
        n = len(self.nodes)
        self.threads: list = [None] * n
        self._executors: list = [None] * n
        self._failed: list = [None] * n     # an error a task raised, raised again by _spin
        self._ended: list = [False] * n     # the thread of executor i has ended
        # Held while a task is given to executor i and while it is shut down: a thread of its
        # own (a capture, a bag player) may hand over until its node is destroyed.
        self._locks = [threading.Lock() for _ in range(n)]
        self._stop_flags = [threading.Event() for _ in range(n)]
        # The wake of each node's thread (single): a guard condition of the node, so it lives
        # as long as the node (the executor's own guard is what shutdown destroys too early),
        # in a group of its own (never left out of the wait set while another callback runs).
        self._wakes = [None if self.executor == 'events' else node.create_guard_condition(
            lambda: None, callback_group=MutuallyExclusiveCallbackGroup())
            for node in self.nodes]
        for i in range(n):              # every executor first: a failure starts no thread
            self._prepare(i)
        for t in self.threads:
            t.start()

    def _new_executor(self, i: int, node):
        if self.executor == 'events':
            from stewart_vision.ros import intra_process
            ex = _events_executor(self.context)
            intra_process.hub(node.context).wake_with(node, self._submitter(i, ex))
        else:
            from rclpy.executors import SingleThreadedExecutor
            ex = SingleThreadedExecutor(context=self.context)
        ex.add_node(node)
        return ex

    def _submitter(self, i: int, executor):
        """``submit(fn)``: ``fn`` as a task on node ``i``'s executor. What it raises is kept
        and raised again on the node's thread once spin_once returns (rclpy 7.1.5's
        EventsExecutor crashes the process on a task that raises). Once the thread has ended
        it submits nothing (None): no task would ever run; start_node's new executor wakes
        for what waits."""
        def submit(fn):
            def task():
                try:
                    fn()
                except BaseException as exc:  # noqa: BLE001 - raised again by _spin
                    self._failed[i] = exc
            with self._locks[i]:
                if self._ended[i] or self._executors[i] is not executor:
                    return None
                return executor.create_task(task)
        return submit

    def _prepare(self, i: int) -> None:
        self._failed[i] = None
        self._ended[i] = False
        self._executors[i] = ex = self._new_executor(i, self.nodes[i])
        self._stop_flags[i] = stop = threading.Event()
        self.threads[i] = threading.Thread(target=self._spin,
                                           args=(i, ex, self.nodes[i].get_name(), stop),
                                           name=self.nodes[i].get_name(), daemon=True)

    def start_node(self, i: int) -> None:
        """Spin node ``i`` again after :meth:`stop_node`, on a new executor and thread."""
        if self.threads[i].is_alive():
            raise RuntimeError(f'node {self.nodes[i].get_name()} still spins: stop it first')
        self._shutdown_executor(i)      # a thread that ended by itself left its executor
        self._prepare(i)
        self.threads[i].start()

    def _spin(self, i: int, executor, name: str, stop: threading.Event) -> None:
        from rclpy.executors import ExternalShutdownException
        poll_s = EVENTS_POLL_S if self.executor == 'events' else None
        try:
            while not stop.is_set() and executor.context.ok():
                executor.spin_once(timeout_sec=poll_s)
                if self._failed[i] is not None:
                    raise self._failed[i]
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001 - reported, and the caller stops
            if executor.context.ok():
                self.errors.append(f'{name}: {exc!r}')
                print(f'[ERROR] node {name} stopped: {exc!r}', file=sys.stderr, flush=True)
                if os.environ.get('STEWART_VISION_DEBUG'):
                    import traceback
                    traceback.print_exc()
        finally:
            self._ended[i] = True       # submits no more tasks; the stopper shuts it down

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

    def _request_stop(self, i: int) -> None:
        self._stop_flags[i].set()
        with self._locks[i]:
            if self._ended[i] or self._executors[i] is None:
                return
            try:
                if self._wakes[i] is None:
                    self._executors[i].create_task(_noop)   # spin_once returns after a task
                else:
                    self._wakes[i].trigger()
            except Exception:  # noqa: BLE001 - the node is already destroyed: nothing spins it
                pass

    def stop_node(self, i: int, timeout_s: float = STOP_TIMEOUT_S) -> bool:
        """Stop spinning node ``i`` (a stopped camera, in a test) and keep the node; True
        once its thread has ended."""
        self._request_stop(i)
        self.threads[i].join(timeout_s)
        if self.threads[i].is_alive():
            return False
        self._shutdown_executor(i)
        return True

    def _shutdown_executor(self, i: int) -> None:
        """Shut the executor of ended thread ``i`` down (nothing of it is in flight)."""
        with self._locks[i]:
            executor, self._executors[i] = self._executors[i], None
            if executor is not None:
                try:
                    executor.shutdown(timeout_sec=0)
                except Exception:  # noqa: BLE001 - the context is already gone
                    pass

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop every thread, wait up to ``timeout_s`` for the callbacks in flight, destroy
        the nodes whose threads ended (see the module doc)."""
        for i in range(len(self.nodes)):
            self._request_stop(i)
        end = time.monotonic() + timeout_s
        for t in self.threads:
            t.join(max(0.0, end - time.monotonic()))
        ended = [i for i, t in enumerate(self.threads) if not t.is_alive()]
        for i in ended:                 # every callback has returned: nothing is in flight
            self._shutdown_executor(i)
        for i, (node, t) in enumerate(zip(self.nodes, self.threads)):
            if i not in ended:
                print(f'[WARN] node {node.get_name()} did not stop within {timeout_s:g} s (a '
                      'callback still runs); it is left to the process exit', file=sys.stderr,
                      flush=True)
                continue
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - the context may already be gone
                pass
