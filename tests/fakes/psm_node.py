"""A fake dVRK PSM: a ROS 1 node speaking the CRTK topics, backed by the simulated PSM.

    PYTHONPATH=<repo>:<repo>/tests python -m fakes.psm_node [--arm PSM1] [--stiffness 0]
        [--rate 1000] [--duration 60]

Publishes /ARM/measured_js (JointState), /ARM/measured_cf (WrenchStamped: the raw
simulated sensor sample), /ARM/measured_cp (PoseStamped, every 10th tick) and
/ARM/operating_state (std_msgs/String, latched, on change and at 10 Hz); subscribes /ARM/servo_jp (JointState),
/ARM/hold (Empty) and /ARM/state_command (std_msgs/String "enable" / "disable").
Stamps are wall-clock ROS time. Exits after `--duration` s or when its parent goes away.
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
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--duration", type=float, default=60.0)
    a = ap.parse_args(argv)

    from hw_interfaces.transports.dvrk_ros import import_rospy
    rospy = import_rospy()
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty, String

    from robots import Scene, load_robot

    from hw_interfaces.clock import WallClock
    from hw_interfaces.platforms import PsmArm
    from hw_interfaces.log import pose_xyzquat
    from hw_interfaces.sim import SimBackend
    from hw_interfaces.transports.irep_server import UniformStiffness

    spec = PsmArm.spec
    robot = load_robot("dvrk_psm")
    clock = WallClock()
    sim = SimBackend(robot, clock, period=1.0 / spec.servo_rate, params=spec.sim,
                     mount=spec.mount, scene=Scene.default(robot),
                     tissue=UniformStiffness(a.stiffness) if a.stiffness > 0 else None)
    sim.open()
    lock = threading.Lock()
    state = {"s": "DISABLED"}
    t0_wall = time.time() - clock.now()

    rospy.init_node(f"fake_{a.arm.lower()}", disable_signals=True)
    ns = f"/{a.arm}/"
    pub_js = rospy.Publisher(ns + "measured_js", JointState, queue_size=1, tcp_nodelay=True)
    pub_cf = rospy.Publisher(ns + "measured_cf", WrenchStamped, queue_size=1, tcp_nodelay=True)
    pub_cp = rospy.Publisher(ns + "measured_cp", PoseStamped, queue_size=1)
    pub_st = rospy.Publisher(ns + "operating_state", String, queue_size=10, latch=True)

    def on_servo(msg):
        with lock:
            if state["s"] == "ENABLED" and len(msg.position) == robot.nq:
                sim.send_joint_command(list(msg.position))

    def on_hold(_msg):
        with lock:
            sim.hold()

    def on_state(msg):
        cmd = msg.data.strip().lower()
        with lock:
            if cmd in ("enable", "disable"):
                sim.set_enabled(cmd == "enable")
                state["s"] = "ENABLED" if cmd == "enable" else "DISABLED"
        pub_st.publish(String(state["s"]))

    rospy.Subscriber(ns + "servo_jp", JointState, on_servo, queue_size=1, tcp_nodelay=True)
    rospy.Subscriber(ns + "hold", Empty, on_hold, queue_size=1)
    rospy.Subscriber(ns + "state_command", String, on_state, queue_size=10)
    pub_st.publish(String(state["s"]))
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
            T = robot.fk(js.q)
            p = PoseStamped()
            p.header.stamp = stamp
            (p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x,
             p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w) = pose_xyzquat(T)
            pub_cp.publish(p)
        if k % 100 == 0:
            pub_st.publish(String(state["s"]))  # 10 Hz, besides each change
        if k % 500 == 0 and os.getppid() != ppid:
            break
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
