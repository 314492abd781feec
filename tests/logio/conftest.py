import pytest

from tests.logio.jscheck import js_checker


@pytest.fixture(scope="session")
def mcap_js():
    """path -> summary from the TypeScript MCAP reader (skips when Node/packages are unavailable)."""
    return js_checker()
