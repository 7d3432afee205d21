import pathlib

import pytest

HERE = pathlib.Path(__file__).parent


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items):
    """Every test in test/ros/ carries the marker ``ros``."""
    for item in items:
        if HERE in item.path.parents:
            item.add_marker(pytest.mark.ros)
