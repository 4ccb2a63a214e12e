"""The channel's mailboxes (cosim/isolation/channel.py) between two real processes over a real
shared segment, eventfd doorbells and pipes; the isolated slaves that use them are tested
end to end in test_isolation.py."""

import mmap
import os
import threading
import time

import pytest

from walkassist.cosim.isolation.channel import REQUESTS, SPIN_S, Mailbox


@pytest.fixture
def link():
    """The two ends of one direction, in this process: (sender, receiver, pipe write end)."""
    memory = mmap.mmap(-1, 8192)
    r, w = os.pipe()
    bell, alarm = Mailbox.doorbell(), Mailbox.new_alarm()
    sender = Mailbox(memory, REQUESTS, bell, w, alarm)
    receiver = Mailbox(memory, REQUESTS, bell, r, alarm)
    yield sender, receiver, w
    for fd in (r, w, bell, alarm):
        try:
            os.close(fd)
        except OSError:
            pass


def test_messages_short_and_long_arrive_whole_and_in_order(link):
    sender, receiver, _ = link
    long = bytes(range(256)) * 1000  # 256 kB: by the pipe, longer than its buffer
    got = []

    def receive():
        for _ in range(3):
            assert receiver.wait(5.0)
            got.append(receiver.take())

    thread = threading.Thread(target=receive)
    thread.start()
    for message in (b"step", long, b""):
        sender.post(message)
        while len(got) < [b"step", long, b""].index(message) + 1 and thread.is_alive():
            time.sleep(0.0005)  # one message at a time: the next after this one is taken
    thread.join(10.0)
    assert got == [b"step", long, b""]


def test_a_wait_times_out_when_nothing_comes(link):
    # never before its time (how long after depends on the machine's load: not a bound)
    _, receiver, _ = link
    for timeout in (0.05, SPIN_S / 4):  # blocking after the polling, and within it
        t0 = time.perf_counter()
        assert receiver.wait(timeout) is False
        assert time.perf_counter() - t0 >= timeout
        assert receiver.wait(timeout, spin=False) is False


def test_a_message_is_seen_while_polling_and_while_blocked(link):
    sender, receiver, _ = link
    for delay in (SPIN_S / 10, 20 * SPIN_S):  # within the polling, then after it blocked
        timer = threading.Timer(delay, sender.post, (b"x",))
        t0 = time.perf_counter()  # before the timer: it posts no sooner than delay after
        timer.start()
        assert receiver.wait(5.0) is True
        assert time.perf_counter() - t0 >= delay * 0.9
        timer.join()
        assert receiver.take() == b"x"


def test_a_nudge_wakes_a_blocked_receiver_to_poll_for_the_message_not_to_return(link):
    sender, receiver, _ = link
    returned = []
    thread = threading.Thread(target=lambda: returned.append(receiver.wait(5.0, spin=False)))
    thread.start()
    time.sleep(0.02)  # blocked by now
    sender.nudge()
    time.sleep(SPIN_S / 2)
    assert not returned  # woken, it polls: a nudge is not a message
    sender.post(b"soon")
    thread.join(5.0)
    assert returned == [True] and receiver.take() == b"soon"
    sender.nudge()  # a nudge nobody waited for: the next wait still waits for a message
    assert receiver.wait(0.05, spin=False) is False


def test_the_receiver_learns_long_waits_and_comes_back_to_polling(link):
    sender, receiver, _ = link
    assert receiver.expected_s == 0.0
    for _ in range(10):  # waits of 5 SPIN_S: it should stop polling
        timer = threading.Timer(5 * SPIN_S, sender.post, (b"y",))
        timer.start()
        receiver.wait(5.0)
        timer.join()
        receiver.take()
    assert SPIN_S < receiver.expected_s <= 4 * SPIN_S  # a long wait counts 4 SPIN_S at most
    for _ in range(30):  # messages that are there at once
        sender.post(b"z")
        receiver.wait(5.0)
        receiver.take()
    assert receiver.expected_s < SPIN_S / 10


def test_a_sender_that_closes_its_pipe_is_gone(link):
    _, receiver, w = link
    threading.Timer(0.01, os.close, (w,)).start()
    assert receiver.wait(5.0) is True
    assert receiver.take() is None  # the caller reports the other side gone


def test_across_a_fork_the_doorbell_counts_one_per_message(link):
    """A forked child answers every message; the doorbell is back at zero after each."""
    sender, receiver, w = link
    memory = mmap.mmap(-1, 8192)
    back_r, back_w = os.pipe()
    back_bell = Mailbox.doorbell()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            os.close(w)  # the parent's end: its closing must reach the child
            os.close(back_r)
            replies = Mailbox(memory, REQUESTS, back_bell, back_w)
            while receiver.wait():
                message = receiver.take()
                if message is None:
                    break
                replies.post(message[::-1])
        finally:
            os._exit(0)
    os.close(back_w)
    answers = Mailbox(memory, REQUESTS, back_bell, back_r)
    for k in range(2000):
        sender.post(b"%d" % k)
        assert answers.wait(5.0)
        assert answers.take() == (b"%d" % k)[::-1]
    with pytest.raises(BlockingIOError):  # no count left over
        os.eventfd_read(back_bell)
    os.close(w)  # the child sees the master gone and ends
    assert os.waitpid(pid, 0)[1] == 0
    for fd in (back_r, back_bell):
        os.close(fd)
