"""The checkout's root, for tests that read its files or run its modules."""

import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
