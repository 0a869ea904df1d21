"""Real transports behind the Backend protocol, each tested over loopback.

| backend name | also     | platform(s) | address (`palpate run --address`) | wire                          | module   |
|--------------|----------|-------------|-----------------------------------|-------------------------------|----------|
| "ros"        | dvrk_ros | dvrk_psm    | ROS master URI, http://HOST:11311 | CRTK topics over ROS 1 (rospy) | dvrk_ros |
| "rtde"       | ur_rtde  | ur5         | the robot's IP address            | ur_rtde servoJ / rtde_receive + ATI Net F/T (RDT over UDP) | ur_rtde |
| "ros2"       |          | dvrk_psm, ur5 | DOMAIN[:/NAMESPACE] (ROS 2 domain id) | CRTK / ur_robot_driver topics over ROS 2 DDS (cyclonedds) | ros2 |
| "udp"        | irep_udp | any (the IREP's) | HOST[:PORT] of the controller (port 49200) | our IREP UDP protocol (docs/transports.md) | irep_udp |

Importing this package registers the three with `hw_interfaces.registry` (their
platforms, address and options: the command line and the session settings read them
from there); nothing here imports ur_rtde or rospy until such a backend is built. A
transport always runs on wall-clock time (a non-realtime clock passed by connect() is
replaced by a WallClock).
"""
from ..registry import host_port, register_backend
from . import dvrk_ros as _ros
from . import ros2 as _ros2
from . import ur_rtde as _rtde
from .ati_netft import NetFTClient
from .dvrk_ros import DvrkRosBackend, dvrk_ros_factory
from .errors import PeerRestartedError, ProtocolError, StaleReadingError, TransportError
from .irep_udp import DEFAULT_PORT as IREP_PORT
from .irep_udp import IrepUdpBackend, irep_udp_factory
from .timebase import PeerClock
from .ur_rtde import UrRtdeBackend, ur_rtde_factory


def _irep_address(text: str) -> dict:
    host, port = host_port(text, IREP_PORT)
    return {"host": host, "port": port}


def _rtde_address(text: str) -> dict:
    host = text.strip()
    if not host or ":" in host or any(c.isspace() for c in host):
        raise ValueError("give the robot's IP address or host name alone (ur_rtde uses its fixed ports)")
    return {"host": host}


register_backend("ros", dvrk_ros_factory, platforms=("dvrk_psm",), aliases=("dvrk_ros",),
                 summary="dVRK CRTK topics over ROS 1", address="a ROS master URI, http://HOST[:PORT]",
                 parse_address=_ros.master_uri, options=_ros.OPTIONS)
register_backend("rtde", ur_rtde_factory, platforms=("ur5",), aliases=("ur_rtde",),
                 summary="UR controller over ur_rtde, F/T over ATI Net F/T",
                 address="the robot's IP address", parse_address=_rtde_address, options=_rtde.OPTIONS)
register_backend("ros2", _ros2.ros2_factory, platforms=_ros2.PLATFORMS,
                 summary="dVRK CRTK topics / UR driver topics over ROS 2 (DDS, no ROS install)",
                 address=_ros2.ADDRESS, parse_address=_ros2.parse_address, options=_ros2.OPTIONS)
register_backend("udp", irep_udp_factory, aliases=("irep_udp",),
                 summary="our IREP UDP protocol", address=f"HOST[:PORT] (port {IREP_PORT})",
                 parse_address=_irep_address,
                 options={"connect_timeout": "s to wait for the controller's WELCOME (default 2)"})

__all__ = ["NetFTClient", "IrepUdpBackend", "UrRtdeBackend", "DvrkRosBackend", "PeerClock",
           "TransportError", "ProtocolError", "StaleReadingError", "PeerRestartedError"]
