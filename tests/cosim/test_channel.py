"""The channel's waiting and framing (cosim/channel.py) on real pipes; the isolated
slaves that use them are tested end to end in test_isolation.py."""

import os
import threading
import time

import pytest

from walkassist.cosim.channel import SPIN_S, FrameReader, Op, Waiter, encode, frame


@pytest.fixture
def pipe():
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        try:
            os.close(fd)
        except OSError:
            pass


def test_waiter_times_out_when_nothing_comes(pipe):
    r, _ = pipe
    waiter = Waiter(r)
    t0 = time.perf_counter()
    assert waiter.wait(0.05) is False
    assert time.perf_counter() - t0 >= 0.05


def test_waiter_times_out_within_a_timeout_shorter_than_the_spin(pipe):
    r, _ = pipe
    waiter = Waiter(r)
    t0 = time.perf_counter()
    assert waiter.wait(SPIN_S / 4) is False
    assert time.perf_counter() - t0 < SPIN_S / 4 + 0.05


def test_waiter_sees_data_written_while_it_polls_and_while_it_blocks(pipe):
    r, w = pipe
    waiter = Waiter(r)
    os.write(w, b"x")
    assert waiter.wait(1.0) is True  # already there
    os.read(r, 1)
    for delay in (SPIN_S / 10, 20 * SPIN_S):  # within the poll, then after it blocked
        timer = threading.Timer(delay, os.write, (w, b"y"))
        timer.start()
        t0 = time.perf_counter()
        assert waiter.wait(5.0) is True
        assert time.perf_counter() - t0 >= delay * 0.9
        timer.join()
        assert os.read(r, 1) == b"y"


def test_waiter_learns_long_waits_and_comes_back_to_polling(pipe):
    r, w = pipe
    waiter = Waiter(r)
    assert waiter.expected_s == 0.0
    for _ in range(10):  # waits of 5 SPIN_S: it should stop polling
        timer = threading.Timer(5 * SPIN_S, os.write, (w, b"y"))
        timer.start()
        waiter.wait(5.0)
        timer.join()
        os.read(r, 1)
    assert waiter.expected_s > SPIN_S
    assert waiter.expected_s <= 4 * SPIN_S  # a long wait counts as 4 SPIN_S at most
    for _ in range(30):  # replies that are there at once
        os.write(w, b"z")
        waiter.wait(5.0)
        os.read(r, 1)
    assert waiter.expected_s < SPIN_S / 10


def test_waiter_wakes_when_the_writer_closes(pipe):
    r, w = pipe
    waiter = Waiter(r)
    threading.Timer(0.01, os.close, (w,)).start()
    assert waiter.wait(5.0) is True
    assert os.read(r, 1) == b""  # end of file: the caller reports the other side gone


def test_frame_reader_joins_a_request_written_in_pieces(pipe):
    r, w = pipe
    request = frame(encode(Op.STEP, 0, b"a" * 16) + encode(Op.GET, 3))
    reader = FrameReader(r)
    threading.Thread(target=lambda: [os.write(w, request[i:i + 3]) or time.sleep(0.001)
                                     for i in range(0, len(request), 3)]).start()
    assert reader.read() == request


def test_frame_reader_keeps_the_next_request(pipe):
    r, w = pipe
    first, second = frame(encode(Op.GET, 1)), frame(encode(Op.CLOSE))
    os.write(w, first + second)
    reader = FrameReader(r)
    assert reader.read() == first
    assert reader.read() == second
    os.close(w)
    assert reader.read() is None


def test_frame_reader_says_end_of_file_in_a_partial_request(pipe):
    r, w = pipe
    os.write(w, frame(encode(Op.GET, 1))[:5])
    os.close(w)
    assert FrameReader(r).read() is None
