"""The byte link on a real pty: every byte written arrives, in order, even when the kernel's
pty buffer fills and a write goes out in pieces; a closed link refuses to write; a read hands
back everything that arrived, an empty read after its timeout, and an error (not an endless
stream of empty reads) once the other end is gone."""

from __future__ import annotations

import os
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from p2dx_bridge.errors import TransportError
from p2dx_bridge.transport import Link


def _drain(fd: int, want: int, out: bytearray, start_after_s: float) -> None:
    time.sleep(start_after_s)  # let the writer find the buffer full first
    while len(out) < want:
        chunk = os.read(fd, 4096)
        if not chunk:
            return
        out.extend(chunk)


@contextmanager
def _raw_pty_link() -> Iterator[tuple[int, Link]]:
    """A pty pair: its controller side (raw, so the line discipline passes bytes through as
    sent) and a Link on the other side; both closed afterwards."""
    master, slave = os.openpty()
    try:
        tty.setraw(master)
        link = Link(os.ttyname(slave))
        try:
            yield master, link
        finally:
            link.close()
    finally:
        os.close(master)
        os.close(slave)


def test_a_write_larger_than_the_pty_buffer_arrives_whole() -> None:
    with _raw_pty_link() as (master, link):
        payload = bytes(range(256)) * 512  # 128 KiB: several times a pty's buffer
        got = bytearray()
        reader = threading.Thread(target=_drain, args=(master, len(payload), got, 0.2))
        reader.start()
        link.write(payload)
        reader.join(30)
        assert bytes(got) == payload


def test_a_closed_link_raises_instead_of_writing_to_a_reused_descriptor() -> None:
    master, slave = os.openpty()
    try:
        link = Link(os.ttyname(slave))
        old_fd = link._port.fd
        other_r, other_w = os.pipe()
        link.close()
        # the link's old descriptor number is free again: make it a pipe's writing end
        os.dup2(other_w, old_fd)
        try:
            with pytest.raises(TransportError):
                link.write(b"\xfa\xfb\x03\x00\x00\x00")
            os.set_blocking(other_r, False)
            with pytest.raises(BlockingIOError):
                os.read(other_r, 16)  # nothing landed in the pipe
        finally:
            os.close(old_fd)
            os.close(other_r)
            os.close(other_w)
    finally:
        os.close(master)
        os.close(slave)


def test_a_read_returns_what_arrived_then_nothing_after_its_timeout() -> None:
    with _raw_pty_link() as (master, link):
        # a full 16-reading SIP frame's worth and a command, written at once: one read
        sip_sized = bytes(range(203)) + b"\xfa\xfb\x03\x00\x00\x00"
        os.write(master, sip_sized)
        assert link.read(1.0) == sip_sized
        t0 = time.monotonic()
        assert link.read(0.2) == b""
        waited = time.monotonic() - t0
        # it waited (not a busy return) and came back; the upper bound only guards a hang
        assert 0.15 <= waited < 5.0


def test_a_read_on_a_pty_whose_controller_side_closed_raises() -> None:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    link = Link(name)
    try:
        os.close(master)  # the emulator (or a USB adapter) went away
        with pytest.raises(TransportError, match=name):
            for _ in range(3):
                link.read(0.5)
    finally:
        link.close()
        os.close(slave)
