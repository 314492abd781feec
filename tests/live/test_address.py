"""`--live [[HOST:]PORT]`: parsing and what counts as loopback."""

import pytest

from rig.errors import UsageError
from rig.live.address import DEFAULT_HOST, DEFAULT_PORT, LiveAddress, is_loopback, parse_live_address


@pytest.mark.parametrize(
    "text, expected",
    [
        (None, LiveAddress(DEFAULT_HOST, DEFAULT_PORT, False)),
        ("", LiveAddress(DEFAULT_HOST, DEFAULT_PORT, False)),
        ("8766", LiveAddress(DEFAULT_HOST, 8766, False)),
        ("0", LiveAddress(DEFAULT_HOST, 0, False)),
        ("65535", LiveAddress(DEFAULT_HOST, 65535, False)),
        ("127.0.0.1:9000", LiveAddress("127.0.0.1", 9000, True)),
        ("0.0.0.0:8765", LiveAddress("0.0.0.0", 8765, True)),
        ("localhost:1", LiveAddress("localhost", 1, True)),
        ("[::1]:8765", LiveAddress("::1", 8765, True)),
        ("[::]:0", LiveAddress("::", 0, True)),
        (" 8767 ", LiveAddress(DEFAULT_HOST, 8767, False)),
    ],
)
def test_addresses_parse(text, expected):
    assert parse_live_address(text) == expected


@pytest.mark.parametrize(
    "text, says",
    [
        ("65536", "0 to 65535"),
        ("-1", "PORT or HOST:PORT"),
        ("localhost", "PORT or HOST:PORT"),
        ("eight", "PORT or HOST:PORT"),
        (":8765", "host is empty"),
        ("host:", "0 to 65535"),
        ("host:port", "0 to 65535"),
        ("::1:8765", "brackets"),
        ("[::1]8765", "[ADDRESS]:PORT"),
        ("[::1", "[ADDRESS]:PORT"),
        ("1.2.3.4:99999", "0 to 65535"),
        ("8765.5", "PORT 0 to 65535"),
        ("host:with:colons", "with one colon"),
        ("::1", "[::1]:8765"),
    ],
)
def test_bad_addresses_are_one_line_usage_errors(text, says):
    with pytest.raises(UsageError) as info:
        parse_live_address(text)
    message = str(info.value)
    assert says in message and text.strip() in message and "\n" not in message


def test_urls():
    assert LiveAddress().url() == "ws://127.0.0.1:8765"
    assert LiveAddress("::1", 8765, True).url(9000) == "ws://[::1]:9000"


@pytest.mark.parametrize("host", ["127.0.0.1", "127.1.2.3", "::1", "localhost"])
def test_loopback_hosts(host):
    assert is_loopback(host)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.2", "10.0.0.1", "8.8.8.8", "no-such-host.invalid", ""])
def test_other_hosts_are_not_loopback(host):
    assert not is_loopback(host)


@pytest.mark.parametrize("text", ["-1", "8765.5", "-8765", "1.5"])
def test_a_number_that_is_no_port_is_not_offered_as_a_host(text):
    with pytest.raises(UsageError) as info:
        parse_live_address(text)
    assert f"{text}:8765" not in str(info.value)


@pytest.mark.parametrize("text", ["localhost", "rig-pc.lab", "10.0.0.1"])
def test_a_host_without_a_port_is_offered_one(text):
    with pytest.raises(UsageError, match=rf"--live {text}:8765"):
        parse_live_address(text)
