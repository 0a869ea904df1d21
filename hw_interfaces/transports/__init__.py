"""Real transports behind the Backend protocol, each tested over loopback.

| backend name | platform(s) | wire                                   | module      |
|--------------|-------------|----------------------------------------|-------------|
| "irep_udp"   | irep (any)  | our IREP UDP protocol (docs/transports.md) | irep_udp |
| "ur_rtde"    | ur5         | ur_rtde servoJ / rtde_receive + ATI Net F/T (RDT over UDP) | ur_rtde |
| "dvrk_ros"   | dvrk_psm    | CRTK topics over ROS 1 (rospy)         | dvrk_ros    |

Importing this package registers the three names with `hw_interfaces.connect`; nothing
here imports ur_rtde or rospy until such a backend is built. A transport always runs on
wall-clock time (a non-realtime clock passed by connect() is replaced by a WallClock).
"""
from ..platforms import register_backend
from .ati_netft import NetFTClient
from .dvrk_ros import DvrkRosBackend, dvrk_ros_factory
from .errors import PeerRestartedError, ProtocolError, StaleReadingError, TransportError
from .irep_udp import IrepUdpBackend, irep_udp_factory
from .timebase import PeerClock
from .ur_rtde import UrRtdeBackend, ur_rtde_factory

register_backend("irep_udp", irep_udp_factory)
register_backend("ur_rtde", ur_rtde_factory)
register_backend("dvrk_ros", dvrk_ros_factory)

__all__ = ["NetFTClient", "IrepUdpBackend", "UrRtdeBackend", "DvrkRosBackend", "PeerClock",
           "TransportError", "ProtocolError", "StaleReadingError", "PeerRestartedError"]
