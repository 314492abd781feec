"""Every figure a test draws is closed after it."""

import pytest


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    from rig.figures import pyplot

    pyplot().close("all")
