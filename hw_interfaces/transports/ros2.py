"""The backend name "ros2": the dVRK PSM (`dvrk_ros2`) or the UR (`ur_ros2`) over ROS 2.

    connect("dvrk_psm", backend="ros2", domain_id=0, namespace="/", arm_name="PSM1")
    connect("ur5", backend="ros2", domain_id=0, namespace="/")

Nothing here imports cyclonedds until a backend is built (then a missing package is a
SetupError saying `pip install 'palpate[ros2]'`). The address of a ROS 2 robot is its
domain and namespace: "DOMAIN" or "DOMAIN:/NAMESPACE" (`parse_address`).
"""
from __future__ import annotations

from typing import Any

from ..errors import SetupError
from .ros2_node import MAX_DOMAIN_ID, import_cyclonedds

PLATFORMS = ("dvrk_psm", "ur5")
ADDRESS = "ROS 2 domain id and namespace, DOMAIN or DOMAIN:/NAMESPACE (e.g. 0 or 42:/lab)"
OPTIONS = {
    "domain_id": f"ROS 2 domain id, 0-{MAX_DOMAIN_ID} (default ROS_DOMAIN_ID, else 0)",
    "namespace": "ROS 2 namespace in front of the topics (default /)",
    "dds_config": "Cyclone DDS XML (default: CYCLONEDDS_URI)",
    "arm_name": "dVRK arm namespace, e.g. PSM1",
    "wrench_topic": "force/torque topic (geometry_msgs/WrenchStamped), full ROS 2 name",
    "connect_timeout": "s to wait for the first joint message and the subscribers",
}


def parse_address(text: str) -> dict:
    """{"domain_id": int, "namespace": str} from "DOMAIN" or "DOMAIN:/NAMESPACE";
    ValueError saying what is wrong."""
    dom, sep, ns = text.strip().partition(":")
    if not dom.strip().isdigit() or not 0 <= int(dom) <= MAX_DOMAIN_ID:
        raise ValueError(f"domain id {dom!r} is not a number in 0-{MAX_DOMAIN_ID}")
    out: dict = {"domain_id": int(dom)}
    if sep:
        out["namespace"] = ns.strip() or "/"
    return out


def ros2_factory(adapter_cls, robot, *, clock, scene=None, tissue=None, seed: int = 0,
                 q0=None, **options: Any):
    """Build the ROS 2 backend of `adapter_cls`'s platform (the other keyword options go
    to `dvrk_ros2_factory` or `ur_ros2_factory`)."""
    platform = adapter_cls.spec.name
    if platform not in PLATFORMS:
        raise SetupError(f"backend 'ros2' drives {', '.join(PLATFORMS)}, not {platform!r}")
    import_cyclonedds()
    if platform == "dvrk_psm":
        from .dvrk_ros2 import dvrk_ros2_factory as factory
    else:
        from .ur_ros2 import ur_ros2_factory as factory
    return factory(adapter_cls, robot, clock=clock, tissue=tissue, q0=q0, **options)
