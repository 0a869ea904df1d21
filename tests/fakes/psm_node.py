"""A fake dVRK PSM: a ROS 1 node speaking the CRTK topics with the dVRK's own types and
frames, backed by the simulated PSM.

    PYTHONPATH=<repo>:<repo>/tests python -m fakes.psm_node [--arm PSM1] [--stiffness 0]
        [--phantom NAME|FILE.csv [--organ-offset DX DY DZ]] [--rate 1000] [--duration 60]

Publishes /ARM/measured_js (sensor_msgs/JointState), /ARM/measured_cf
(geometry_msgs/WrenchStamped: the raw simulated sensor sample), /ARM/measured_cp
(geometry_msgs/PoseStamped, every 10th tick, in the dVRK's tool-tip frame of the Large
Needle Driver 400006: frame 6 rotated, no translation, i.e. the model's `tip` pose times
the inverse of `dvrk_ros.tip_in_cp`) and /ARM/operating_state (crtk_msgs/OperatingState,
latched, on change and at 10 Hz); subscribes /ARM/servo_jp (JointState), /ARM/hold
(std_msgs/Empty) and /ARM/state_command (crtk_msgs/StringStamped "enable" / "disable").
The tissue: `--stiffness K` N/m everywhere on the default organ, or `--phantom` placed
as `palpate run` places it (`fakes.world`). Stamps are wall-clock ROS time. Exits after
`--duration` s or when its parent goes away.
"""
from __future__ import annotations

import argparse
import os
import threading
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm", default="PSM1")
    ap.add_argument("--stiffness", type=float, default=0.0)
    ap.add_argument("--phantom", default=None)
    ap.add_argument("--organ-offset", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=60.0)
    a = ap.parse_args(argv)

    from hw_interfaces.transports.dvrk_ros import import_rospy, tip_in_cp
    rospy = import_rospy()
    import numpy as np
    import pinocchio as pin
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from hw_interfaces.clock import WallClock
    from hw_interfaces.platforms import PsmArm
    from hw_interfaces.sim import SimBackend
    from hw_interfaces.transports.crtk_types import crtk_classes
    from hw_interfaces.transports.irep_server import UniformStiffness

    from fakes.world import session_world

    OperatingState, StringStamped = crtk_classes()
    spec = PsmArm.spec
    robot, scene, tissue = session_world("dvrk_psm", a.phantom, a.organ_offset)
    if tissue is None and a.stiffness > 0:
        tissue = UniformStiffness(a.stiffness)
    cp_in_tip = np.linalg.inv(tip_in_cp(robot.tip_radius))
    clock = WallClock()
    sim = SimBackend(robot, clock, period=1.0 / spec.servo_rate, params=spec.sim,
                     mount=spec.mount, scene=scene, tissue=tissue)
    sim.open()
    lock = threading.Lock()
    state = {"s": "DISABLED"}
    t0_wall = time.time() - clock.now()

    rospy.init_node(f"fake_{a.arm.lower()}", disable_signals=True)
    ns = f"/{a.arm}/"
    pub_js = rospy.Publisher(ns + "measured_js", JointState, queue_size=1, tcp_nodelay=True)
    pub_cf = rospy.Publisher(ns + "measured_cf", WrenchStamped, queue_size=1, tcp_nodelay=True)
    pub_cp = rospy.Publisher(ns + "measured_cp", PoseStamped, queue_size=1)
    pub_st = rospy.Publisher(ns + "operating_state", OperatingState, queue_size=10, latch=True)

    def publish_state() -> None:
        m = OperatingState()
        m.header.stamp = rospy.Time.now()
        m.state, m.is_homed, m.is_busy = state["s"], True, False
        pub_st.publish(m)

    def on_servo(msg):
        with lock:
            if state["s"] == "ENABLED" and len(msg.position) == robot.nq:
                sim.send_joint_command(list(msg.position))

    def on_hold(_msg):
        with lock:
            sim.hold()

    def on_state(msg):
        cmd = msg.string.strip().lower()
        with lock:
            if cmd in ("enable", "disable"):
                sim.set_enabled(cmd == "enable")
                state["s"] = "ENABLED" if cmd == "enable" else "DISABLED"
        publish_state()

    rospy.Subscriber(ns + "servo_jp", JointState, on_servo, queue_size=1, tcp_nodelay=True)
    rospy.Subscriber(ns + "hold", Empty, on_hold, queue_size=1)
    rospy.Subscriber(ns + "state_command", StringStamped, on_state, queue_size=10)
    publish_state()
    print("READY", flush=True)

    period = 1.0 / a.rate
    ppid = os.getppid()
    t_end = clock.now() + a.duration
    t_next = clock.now()
    k = 0
    names = list(robot.joint_names)
    while clock.now() < t_end and not rospy.is_shutdown():
        t_next += period
        clock.sleep_until(t_next)
        if clock.now() - t_next > 10 * period:
            t_next = clock.now()
        with lock:
            js = sim.read_state()
            w = sim.read_wrench().wrench
        stamp = rospy.Time.from_sec(t0_wall + js.t)
        m = JointState()
        m.header.stamp = stamp
        m.name, m.position, m.velocity = names, js.q.tolist(), js.qd.tolist()
        pub_js.publish(m)
        c = WrenchStamped()
        c.header.stamp = stamp
        (c.wrench.force.x, c.wrench.force.y, c.wrench.force.z,
         c.wrench.torque.x, c.wrench.torque.y, c.wrench.torque.z) = w.tolist()
        pub_cf.publish(c)
        k += 1
        if k % 10 == 0:
            T = robot.fk(js.q) @ cp_in_tip          # the dVRK's tool-tip frame
            p = PoseStamped()
            p.header.stamp = stamp
            (p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x,
             p.pose.orientation.y, p.pose.orientation.z,
             p.pose.orientation.w) = pin.SE3ToXYZQUAT(pin.SE3(T)).tolist()
            pub_cp.publish(p)
        if k % 100 == 0:
            publish_state()  # 10 Hz, besides each change
        if k % 500 == 0 and os.getppid() != ppid:
            break
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
