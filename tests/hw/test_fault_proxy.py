"""The fault proxy itself under bad input: a datagram it fails on, and a stray sender."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from hw_interfaces.fault_proxy import FaultProxy


@pytest.fixture
def proxy() -> Iterator[FaultProxy]:
    p = FaultProxy(("127.0.0.1", 0), ("127.0.0.1", 9), 0, 0.0, 0.0, 0.0, 0.0)
    yield p
    p.close()


def test_a_datagram_the_proxy_fails_on_is_forwarded_unchanged_and_counted(
    proxy: FaultProxy, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(data: bytes, direction: str) -> bytes | None:
        raise ValueError("cannot rewrite this one")

    monkeypatch.setattr(proxy, "_fault", broken)
    assert proxy._faulted(b"\xfd\x09abc", "to_companion") == b"\xfd\x09abc"
    assert proxy._faulted(b"\xfd\x09xyz", "to_boards") == b"\xfd\x09xyz"
    assert proxy.counts["internal_errors"] == 2
    assert proxy.first_error == "ValueError: cannot rewrite this one"


def test_a_stray_sender_does_not_take_over_the_boards_side(proxy: FaultProxy) -> None:
    """The first sender on the listening port is the boards; a datagram from another
    address is dropped and counted, and the companion's answers still go to the boards."""
    listen = proxy.boards_side.getsockname()
    boards, stray, companion = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3))
    try:
        companion.bind(("127.0.0.1", 0))
        companion.settimeout(2.0)
        proxy.forward = companion.getsockname()
        boards.sendto(b"from-boards", listen)
        stray.sendto(b"from-stray", listen)
        proxy.run(0.5)
        assert companion.recvfrom(100)[0] == b"from-boards"
        assert proxy.counts["foreign_datagrams"] == 1
        assert proxy.boards_addr is not None and proxy.boards_addr[1] == boards.getsockname()[1]
    finally:
        for s in (boards, stray, companion):
            s.close()
