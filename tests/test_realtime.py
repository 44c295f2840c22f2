"""The control loop's real-time scheduling (``robot_client.realtime``): entered and left exactly,
refused with one clear line where it is not available."""

import os
import sys
import threading

import pytest

from racecli.errors import InputError
from racecli.robot_client import realtime as rt

linux = pytest.mark.skipif(not hasattr(os, "SCHED_FIFO"), reason="SCHED_FIFO is Linux's")


def test_priority_zero_changes_nothing():
    interval = sys.getswitchinterval()
    policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    with rt.realtime(0):
        assert sys.getswitchinterval() == interval
        if policy is not None:
            assert os.sched_getscheduler(0) == policy
    assert sys.getswitchinterval() == interval


@linux
def test_fifo_inside_the_block_only_and_only_for_this_thread():
    interval = sys.getswitchinterval()
    policy = os.sched_getscheduler(0)
    seen = {}
    go = threading.Event()

    def other():  # a thread started before the block (the loop's inference thread)
        go.wait(10)
        seen["other"] = os.sched_getscheduler(0)

    worker = threading.Thread(target=other)
    worker.start()
    try:
        with rt.realtime(10):
            seen["inside"] = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, sys.getswitchinterval()
            go.set()
            worker.join()
    except InputError as exc:  # this machine does not let the process use SCHED_FIFO
        go.set()
        worker.join()
        assert "not permitted" in str(exc) and "rtprio" in str(exc)
        pytest.skip(str(exc))
    assert seen["inside"] == (os.SCHED_FIFO, 10, rt.SWITCH_INTERVAL)
    assert seen["other"] == policy
    assert os.sched_getscheduler(0) == policy and sys.getswitchinterval() == interval


@linux
def test_restored_when_the_block_raises():
    policy = os.sched_getscheduler(0)
    interval = sys.getswitchinterval()
    try:
        with rt.realtime(5):
            raise KeyError("the loop failed")
    except KeyError:
        pass
    except InputError as exc:
        pytest.skip(str(exc))
    assert os.sched_getscheduler(0) == policy and sys.getswitchinterval() == interval


@linux
def test_not_permitted_is_one_clear_error(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(rt.os, "sched_setscheduler", refuse)
    interval = sys.getswitchinterval()
    with pytest.raises(InputError, match=r"--realtime-priority 20: SCHED_FIFO is not permitted .*rtprio limit"):
        with rt.realtime(20):
            pass
    assert sys.getswitchinterval() == interval


@pytest.mark.parametrize("priority", [-1, 100])
def test_out_of_range_is_refused(priority, monkeypatch):
    if not hasattr(os, "SCHED_FIFO"):
        pytest.skip("SCHED_FIFO is Linux's")
    with pytest.raises(InputError, match="0 \\(off\\) or 1-99"):
        with rt.realtime(priority):
            pass


def test_no_sched_fifo_is_one_clear_error(monkeypatch):
    monkeypatch.delattr(rt.os, "SCHED_FIFO", raising=False)
    with pytest.raises(InputError, match="needs Linux's SCHED_FIFO"):
        with rt.realtime(10):
            pass
