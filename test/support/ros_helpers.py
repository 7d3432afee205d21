"""Spinning helpers for node tests."""

from stewart_vision.ros.spinning import NodeThreads


class Spinner(NodeThreads):
    """Spins each node on its own executor thread (as the pipeline does) until stopped."""

    def __init__(self, context, nodes):
        super().__init__(nodes, context)
