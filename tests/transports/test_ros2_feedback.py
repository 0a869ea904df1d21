"""`ros2_feedback.Feedback` without DDS: joint and wrench messages handed to its callbacks
in the orders two DDS streams can arrive in, on a SimClock. Each test message carries
its instant in the values (joint 0 = wrench fx = the stamp's tick number), so a tick
pairs the right wrench exactly when q[0] == wrench[0]."""
from __future__ import annotations

import numpy as np
import pytest

from hw_interfaces.clock import SimClock
from hw_interfaces.errors import BackendTimeout
from hw_interfaces.transports import ros2_msgs as M
from hw_interfaces.transports.ros2_feedback import Feedback

T = 0.001          # 1 kHz
T0 = 1.7e9         # wall-clock ROS time of tick 0
JS, CF = 1, 2      # writer handles


def js(k: int, dt: float = 0.0) -> M.JointState:
    return M.JointState(M.header(T0 + k * T + dt), position=[float(k)] + [0.0] * 5)


def cf(k: int, dt: float = 0.0) -> M.WrenchStamped:
    return M.WrenchStamped(M.header(T0 + k * T + dt), M.Wrench(M.Vector3(float(k), 0.0, 0.0)))


class Rig:
    """A Feedback on a SimClock; `js(k)` / `cf(k)` deliver tick k's messages now."""

    def __init__(self, max_wait: float = 0.1) -> None:
        self.clock = SimClock(100.0)
        self.fb = Feedback(6, T, self.clock, max_wait=max_wait)  # its tick thread not started

    def js(self, k, dt=0.0, writer=JS):
        self.fb.on_joint_state(js(k, dt), writer)

    def cf(self, k, dt=0.0, writer=CF):
        self.fb.on_wrench(cf(k, dt), writer)

    def wait(self, dt):
        self.clock.sleep(dt)

    def released(self):
        """The ticks handed to the tick thread so far as (joint, wrench) tick numbers."""
        with self.fb.ticks._cond:
            out = [(int(t.q[0]), int(t.wrench[0])) for t in self.fb.ticks._ticks]
        return out

    def reading(self):
        """(joints, wrench) tick numbers of what read_state / read_wrench give now."""
        return (int(self.fb.read_state(0.0, "js").q[0]),
                int(self.fb.read_wrench(0.0, "cf").wrench[0]))


def test_each_tick_gets_the_wrench_of_its_instant_whichever_stream_is_late():
    r = Rig()
    for k in range(3):                 # in step: js then cf, as one loop publishes them
        r.js(k)
        r.cf(k)
    for k in range(3, 40):             # the wrench stream 30 ticks late
        r.js(k)
        r.wait(T)
    assert r.reading() == (2, 2)       # tick 3 waits for its wrench: nothing newer yet
    for k in range(3, 40):
        r.cf(k)
    for k in range(40, 60):            # now the joint stream is late
        r.cf(k)
    for k in range(40, 60):
        r.js(k)
        assert r.reading() == (k, k)
    assert r.released() == [(k, k) for k in range(60)]
    assert r.fb.n_unpaired == 0 and r.fb.n_messages == 60


def test_stamps_a_little_apart_pair_within_half_a_period():
    """The dVRK stamps measured_js and measured_cf of one loop itself: microseconds apart,
    either way. A wrench stream of another rate pairs with the newest sample not later
    than the joint stamp plus half a period."""
    r = Rig()
    for k in range(20):
        r.cf(k, dt=+4e-5 if k % 2 else -4e-5)
        r.js(k, dt=-2e-5)
    assert r.released() == [(k, k) for k in range(20)]
    r = Rig()
    for k in range(0, 20, 2):          # a 500 Hz sensor beside the 1 kHz joints
        r.cf(k)
        r.js(k)
        r.js(k + 1)
    r.cf(20)
    assert r.released() == [(k, k - k % 2) for k in range(20)]


def test_a_lost_wrench_pairs_the_neighbour_once_the_next_one_comes():
    r = Rig()
    r.js(0), r.cf(0), r.js(1), r.js(2)     # cf(1) lost
    assert r.released() == [(0, 0)]
    r.cf(2)
    assert r.released() == [(0, 0), (1, 0), (2, 2)]
    assert r.fb.n_unpaired == 0


def test_a_wrench_stream_that_stops_holds_the_joints_max_wait_then_lets_them_go():
    r = Rig(max_wait=0.05)
    r.js(0), r.cf(0)
    for k in range(1, 50):                 # the sensor stopped after tick 0
        r.js(k)
        r.wait(T)
    assert r.released() == [(0, 0)]        # held: their wrench may still come
    for k in range(50, 60):
        r.js(k)
        r.wait(T)
    # tick 1 waited 50 ms: it and all after it go with the last wrench, no more waiting
    assert r.released() == [(0, 0)] + [(k, 0) for k in range(1, 60)]
    r.js(60)
    assert r.reading() == (60, 0)          # at once: the wrench reads as old
    assert r.fb.n_unpaired == 60
    assert r.fb.read_wrench(0.0, "cf").t < r.fb.read_state(0.0, "js").t - 0.05
    r.cf(61), r.js(61), r.js(62)           # the sensor is back: pairing again
    r.cf(62)
    assert r.released()[-2:] == [(61, 61), (62, 62)]


def test_a_wrench_on_another_clock_is_paired_by_arrival():
    """A sensor stamping on a clock 10 s off (not the arm's ROS time): no waiting."""
    r = Rig()
    for k in range(10):
        r.js(k)
        r.cf(k, dt=-10.0)
        r.wait(T)
    # the first joint sample came before any wrench; then each gets the newest wrench
    assert r.released() == [(0, 0)] + [(k, k - 1) for k in range(1, 10)]
    assert r.fb.n_unpaired == 0


def test_restarts_reset_the_stream_and_no_wrench_is_a_timeout():
    r = Rig()
    r.js(0)
    assert r.released() == [(0, 0)]        # no wrench yet: the tick has zeros
    with pytest.raises(BackendTimeout, match="force sensor"):
        r.fb.read_wrench(0.0, "cf")
    r.cf(0), r.js(1), r.cf(1)
    r.js(0, writer=7)                       # a new joint writer, stamps from the start
    r.cf(0, writer=8)                       # and a new wrench writer
    assert r.fb.n_peer_restarts == 1 and r.fb.restarted
    assert r.released()[-1] == (0, 0) and r.reading() == (0, 0)
    r.js(0, writer=7), r.cf(0, writer=8)    # a repeated stamp of each stream is dropped
    assert r.fb.n_out_of_order == 2 and r.fb.n_peer_restarts == 1
    assert np.isfinite(r.fb.read_state(0.0, "js").t)
