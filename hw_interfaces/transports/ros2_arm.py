"""What the ROS 2 arm backends share (`dvrk_ros2`, `ur_ros2`).

Each owns one DDS participant (`ros2_node.Ros2Node`) and one `ros2_feedback.Feedback`
(the joint state as the tick, paired with the wrench of its instant by stamp; stamps
mapped onto the local clock; peer restarts). Opening subscribes the joint state and the
wrench best-effort, then waits, `connect_timeout` s each, for the first joint state
and for a subscriber on every command topic: a missing peer is a `BackendTimeout`
saying which, with the connection closed. Times are s, on the backend's clock (a
realtime clock given to it, else a WallClock).
"""
from __future__ import annotations

from typing import Any, Iterable, Optional, Sequence

from ..backend import JointReading, TickCallback, WrenchReading
from ..clock import Clock, WallClock
from ..errors import BackendTimeout, SetupError
from . import ros2_msgs as M
from .ros2_feedback import Feedback
from .ros2_node import Ros2Node


class Ros2ArmBackend:
    """Base of a ROS 2 arm backend: the node, the feedback, the first checks on open;
    subclasses add their topics, commands and operating state."""

    name = "ros2"

    def __init__(self, n_joints: int, period: float, clock: Optional[Clock], *,
                 domain_id: Optional[int], dds_config: Optional[str], connect_timeout: float,
                 joint_names: Optional[Sequence[str]] = None) -> None:
        self.n_joints = int(n_joints)
        self.period = float(period)
        self.clock = clock if clock is not None and clock.realtime else WallClock()
        self.domain_id = domain_id
        self.dds_config = dds_config
        self.connect_timeout = float(connect_timeout)
        self.feedback = Feedback(self.n_joints, self.period, self.clock, joint_names=joint_names)
        self.node: Optional[Ros2Node] = None
        self.joint_topic = ""      # set by the subclass: the topic whose messages are the ticks
        self.wrench_topic = ""

    @property
    def n_peer_restarts(self) -> int:
        return self.feedback.n_peer_restarts

    def _start_node(self) -> Ros2Node:
        """A new participant, the feedback started, the joint state and the wrench subscribed."""
        node = self.node = Ros2Node(self.domain_id, dds_config=self.dds_config)
        fb = self.feedback
        fb.start()
        node.subscribe(self.joint_topic, M.JointState, fb.on_joint_state, sensor_data=True)
        node.subscribe(self.wrench_topic, M.WrenchStamped, fb.on_wrench, sensor_data=True)
        return node

    def _await_peer(self, publishers: Iterable[Any], no_feedback: str, no_subscriber: str) -> None:
        """The first joint state within connect_timeout s, then a subscriber on each of
        `publishers` within as long again; else close and raise BackendTimeout with the
        message that applies."""
        if not self.feedback.wait_first(self.connect_timeout):
            self.close()
            raise BackendTimeout(no_feedback)
        pubs = list(publishers)
        t_end = self.clock.now() + self.connect_timeout
        while any(Ros2Node.n_matched(p) == 0 for p in pubs):
            if self.clock.now() > t_end:
                self.close()
                raise BackendTimeout(no_subscriber)
            self.clock.sleep(0.01)

    def close(self) -> None:
        self.feedback.stop()  # no tick (and so no safety-layer hold) after this
        if self.node is not None:
            self.node.close()
        self.node = None

    def read_state(self, timeout: float = 0.1) -> JointReading:
        return self.feedback.read_state(timeout, self.joint_topic)

    def read_wrench(self, timeout: float = 0.1) -> WrenchReading:
        return self.feedback.read_wrench(timeout, self.wrench_topic)

    def set_tick_callback(self, cb: Optional[TickCallback]) -> None:
        self.feedback.set_tick_callback(cb)


def check_real_arm_options(platform: str, tissue: Any, q0: Any, options: dict, valid: str,
                           connect_timeout: Any) -> None:
    """SetupError for what a factory of a real arm's ros2 backend refuses: simulation
    options (tissue, q0), unknown options (`valid` lists the known ones) and a
    connect_timeout outside (0, 600] s."""
    if tissue is not None or q0 is not None:
        raise SetupError("the ros2 backend talks to a real arm: do not pass tissue= or q0=")
    if options:
        raise SetupError(f"ros2 backend ({platform}): unknown options {sorted(options)}; valid: {valid}")
    if not (isinstance(connect_timeout, (int, float)) and 0 < connect_timeout <= 600):
        raise SetupError(f"ros2 backend: connect_timeout must be a number of seconds in "
                         f"(0, 600], got {connect_timeout!r}")
