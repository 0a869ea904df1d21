"""The two CRTK message types of the ROS 1 transport, exactly as crtk_msgs (1.3) defines them.

| topic             | type                      | fields                                        |
|-------------------|---------------------------|-----------------------------------------------|
| `operating_state` | crtk_msgs/OperatingState  | header, state (DISABLED / ENABLED / PAUSED / FAULT), is_homed, is_busy |
| `state_command`   | crtk_msgs/StringStamped   | header, string ("enable", "disable", "home", ...) |

`crtk_classes()` returns the message classes: those of an installed crtk_msgs package
(a lab's catkin workspace) when importable, else classes generated at run time from
the definitions below by Debian's genpy (`genpy.dynamic.generate_dynamic`, the way
rosbag reads types it has no package for). Either way their type names and MD5 sums are
crtk_msgs's, so a real dVRK console and crtk_python_client accept them; there is no
std_msgs fallback.
"""
from __future__ import annotations

from functools import lru_cache

#: crtk_msgs/msg/OperatingState.msg (its field lines; comments are not part of the type)
OPERATING_STATE = "std_msgs/Header header\nstring state\nbool is_homed\nbool is_busy\n"
#: crtk_msgs/msg/StringStamped.msg
STRING_STAMPED = "std_msgs/Header header\nstring string\n"

_SEPARATOR = "\n" + "=" * 80 + "\n"


@lru_cache(maxsize=1)
def crtk_classes() -> tuple[type, type]:
    """(OperatingState, StringStamped) message classes (see the module docstring).
    Needs rospy importable (`dvrk_ros.import_rospy()` first)."""
    try:
        from crtk_msgs.msg import OperatingState, StringStamped  # type: ignore
        return OperatingState, StringStamped
    except ImportError:
        pass
    import genpy.dynamic  # type: ignore
    from std_msgs.msg import Header  # type: ignore

    out = {}
    for name, text in (("crtk_msgs/OperatingState", OPERATING_STATE),
                       ("crtk_msgs/StringStamped", STRING_STAMPED)):
        # the gendeps --cat layout: the type, then each dependency after a separator
        cat = text + _SEPARATOR + "MSG: std_msgs/Header\n" + Header._full_text
        out.update(genpy.dynamic.generate_dynamic(name, cat))
    return out["crtk_msgs/OperatingState"], out["crtk_msgs/StringStamped"]
