"""A DDS participant that speaks ROS 2's conventions, with no ROS 2 installation.

What a ROS 2 node puts on the wire (rmw, any vendor): the ROS topic `/ns/name` is the
DDS topic `rt/ns/name`; its type is the IDL struct `pkg::msg::dds_::Name_`
(`ros2_msgs`), serialised as XCDR1; the domain is `ROS_DOMAIN_ID` (default 0). QoS here
is what a default rclpy publisher and subscriber use (`rclpy.qos.QoSProfile(depth=10)`):
reliable, volatile, keep-last, so that a default rclpy subscriber matches our writers and
our readers match a default rclpy publisher. Readers of a servo loop's feedback
(`subscribe(..., sensor_data=True)`) are best-effort instead, as rclpy's
qos_profile_sensor_data: they match a reliable or a best-effort publisher, and a lost
packet is a lost sample rather than a stall of that stream until the writer resends it
(a reliable reader delivers each writer's samples in order, so one lost packet holds the
later ones back until it is resent). Writers keep the last 10 samples (rclpy's depth);
readers keep the last `reader_depth` (100: 0.1 s of a 1 kHz stream), so that a receive
thread held up for a moment catches up instead of losing samples (the depth does not
enter QoS matching).

The network side (interfaces, multicast, peers) is Cyclone DDS's configuration:
`CYCLONEDDS_URI` (an XML string or a file://), or `dds_config=` here (the same XML);
`loopback_config()` keeps all traffic on the loopback interface (what the tests use).

    node = Ros2Node(domain_id=0, namespace="/")
    pub = node.publisher("/PSM1/servo_jp", ros2_msgs.JointState)
    node.subscribe("/PSM1/measured_js", ros2_msgs.JointState, on_js)   # on_js(msg, writer)
    pub.write(msg); node.close()

Subscription callbacks run on the node's own receive thread (a WaitSet over all its
readers), not on Cyclone's: Python work never holds up DDS discovery, acknowledgements
or the socket reads. Each gets the message and the writer's instance handle (a new
handle on a topic = a new publisher, e.g. a restarted node); a callback further than
`reader_depth` samples behind loses the oldest (a keep-last history). Exceptions in a
callback are counted (`n_callback_errors`) and the last one kept (`last_callback_error`).
"""
from __future__ import annotations

import os
import re
import sys
import threading
from typing import Any, Callable, Optional

from ..errors import SetupError

MAX_DOMAIN_ID = 232   # Cyclone's default port mapping: 7400 + 250 * domain_id < 65536
_NAME = re.compile(r"^/?([A-Za-z_][A-Za-z0-9_]*)(/[A-Za-z_][A-Za-z0-9_]*)*/?$")


def import_cyclonedds() -> Any:
    """The cyclonedds modules, or a SetupError saying how to install them."""
    try:
        import cyclonedds.core as core
        import cyclonedds.domain as domain
        import cyclonedds.pub as pub
        import cyclonedds.sub as sub
        import cyclonedds.topic as topic
        import cyclonedds.util as util
    except ImportError as exc:
        raise SetupError("the ROS 2 transports need the cyclonedds package: pip install "
                         "'palpate[ros2]' (or pip install cyclonedds)") from exc
    return core, domain, pub, sub, topic, util


def loopback_config() -> str:
    """Cyclone DDS XML keeping discovery and data on the loopback interface (lo).

    Cyclone treats lo as multicast-capable, so discovery is SPDP multicast on lo, as a
    ROS 2 node with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST does; nothing goes out on
    another interface."""
    return ("<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/>"
            "</Interfaces></General></Domain></CycloneDDS>")


def domain_id_from_env() -> int:
    """ROS_DOMAIN_ID, or 0 when unset (ROS 2's default)."""
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        return int(raw)
    except ValueError:
        raise SetupError(f"ROS_DOMAIN_ID={raw!r} is not an integer; set it to the dVRK's / "
                         "robot's domain id (0-101 on Linux) or unset it for 0") from None


def ros_name(*parts: str) -> str:
    """A fully qualified ROS 2 name from parts: ros_name("/", "PSM1", "measured_js") ->
    "/PSM1/measured_js". SetupError for a part that is not a valid ROS 2 name."""
    out = []
    for p in parts:
        p = p.strip()
        if p in ("", "/"):
            continue
        if not _NAME.match(p) or "//" in p:
            raise SetupError(f"{p!r} is not a valid ROS 2 name (letters, digits, '_' and '/'; "
                             "no part starting with a digit)")
        out.append(p.strip("/"))
    return "/" + "/".join(out)


class Ros2Node:
    """One DDS participant on `domain_id` (see the module docstring). Thread-safe writers;
    callbacks on the node's receive thread."""

    def __init__(self, domain_id: Optional[int] = None, *, dds_config: Optional[str] = None,
                 reader_depth: int = 100) -> None:
        core, domain, pub, sub, topic, util = import_cyclonedds()
        # a 1 kHz receive thread in CPython needs the GIL handed over often: the default
        # 5 ms switch interval would let a busy servo loop starve it (process-wide setting)
        sys.setswitchinterval(min(sys.getswitchinterval(), 5e-4))
        self._core, self._pub, self._sub, self._topic, self._util = core, pub, sub, topic, util
        self.domain_id = domain_id_from_env() if domain_id is None else int(domain_id)
        if not 0 <= self.domain_id <= MAX_DOMAIN_ID:
            raise SetupError(f"ROS 2 domain id {self.domain_id} outside 0-{MAX_DOMAIN_ID}; use "
                             "the robot's ROS_DOMAIN_ID (0-101 on Linux)")
        self.reader_depth = int(reader_depth)
        self._domain = domain.Domain(self.domain_id, dds_config) if dds_config else None
        self.participant = domain.DomainParticipant(self.domain_id)
        def qos(depth: int, reliability: Any) -> Any:
            return core.Qos(reliability, core.Policy.Durability.Volatile,
                            core.Policy.History.KeepLast(depth),
                            core.Policy.DataRepresentation(use_cdrv0_representation=True))

        reliable = core.Policy.Reliability.Reliable(util.duration(milliseconds=100))
        self.writer_qos = qos(10, reliable)
        self.reader_qos = qos(self.reader_depth, reliable)
        self.sensor_qos = qos(self.reader_depth, core.Policy.Reliability.BestEffort)
        self._topics: dict[str, Any] = {}
        self._readers: list[tuple[Any, Any, Callable[[Any, int], None]]] = []
        self._writers: list[Any] = []
        self._waitset = core.WaitSet(self.participant)
        self._thread: Optional[threading.Thread] = None
        self._closing = False
        self.n_callback_errors = 0
        self.last_callback_error: Optional[BaseException] = None
        self._lock = threading.Lock()

    def _dds_topic(self, name: str, msg_type: type) -> Any:
        dds_name = "rt" + ros_name(name)
        with self._lock:
            tp = self._topics.get(dds_name)
            if tp is None:
                tp = self._topics[dds_name] = self._topic.Topic(self.participant, dds_name,
                                                                msg_type)
        return tp

    def publisher(self, name: str, msg_type: type) -> Any:
        """A DataWriter for ROS 2 topic `name` (`writer.write(msg)`; thread-safe)."""
        w = self._pub.DataWriter(self.participant, self._dds_topic(name, msg_type),
                                 self.writer_qos)
        self._writers.append(w)
        return w

    def subscribe(self, name: str, msg_type: type, callback: Callable[[Any, int], None], *,
                  sensor_data: bool = False) -> Any:
        """A DataReader for ROS 2 topic `name`; `callback(msg, writer_handle)` per sample,
        on this node's receive thread. `sensor_data`: best-effort (rclpy's
        qos_profile_sensor_data reliability), for a servo loop's feedback streams."""
        r = self._sub.DataReader(self.participant, self._dds_topic(name, msg_type),
                                 self.sensor_qos if sensor_data else self.reader_qos)
        cond = self._core.ReadCondition(r, self._core.SampleState.NotRead
                                        | self._core.ViewState.Any
                                        | self._core.InstanceState.Any)
        with self._lock:
            self._readers.append((r, cond, callback))
            self._waitset.attach(cond)
            if self._thread is None:
                self._thread = threading.Thread(target=self._receive, daemon=True,
                                                name="ros2-receive")
                self._thread.start()
        return r

    def _receive(self) -> None:
        """The receive thread: wait for data on any reader, take it, and call back reader by
        reader, each reader's samples in the order its writers wrote them. DDS orders
        samples per writer only: two topics (joints and wrench) can arrive tens of ms
        apart, so a client pairs them by stamp (`ros2_feedback`), never by arrival."""
        timeout = self._util.duration(milliseconds=50)
        while not self._closing:
            self._waitset.wait(timeout)
            with self._lock:
                subs = list(self._readers)
            for reader, cond, callback in subs:
                if self._closing or not cond.is_triggered():
                    continue
                for s in reader.take(N=self.reader_depth):
                    info = s.sample_info
                    if not info.valid_data:
                        continue
                    try:
                        callback(s, info.publication_handle)
                    except Exception as exc:  # noqa: BLE001 - a bad callback must not stop the rest
                        self.n_callback_errors += 1
                        self.last_callback_error = exc

    @staticmethod
    def n_matched(writer: Any) -> int:
        """Readers matched to `writer` (subscribers of its topic with compatible QoS)."""
        return len(writer.get_matched_subscriptions())

    def close(self) -> None:
        """Stop the receive thread (no callback runs after this returns), then delete the
        participant and everything in it."""
        self._closing = True
        self._waitset.set_trigger(True)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        conds = [c for _, c, _ in self._readers]
        readers = [r for r, _, _ in self._readers]
        for e in [*conds, self._waitset, *readers, *self._writers, *self._topics.values(),
                  self.participant, *([self._domain] if self._domain is not None else [])]:
            e.__del__()  # cyclonedds deletes an entity in __del__ (dds_delete); no other API
        self._readers, self._writers, self._topics = [], [], {}
