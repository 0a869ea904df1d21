"""A fake dVRK PSM on ROS 2: the CRTK topics over DDS (cyclonedds), backed by the simulated PSM.

    PYTHONPATH=<repo>:<repo>/tests python -m fakes.psm_node_ros2 [--arm PSM1]
        [--namespace /] [--domain N] [--stiffness 0 | --phantom NAME|FILE.csv
        [--organ-offset DX DY DZ]] [--rate 1000] [--drop 0.0] [--duration 60]

Publishes /ARM/measured_js (sensor_msgs/JointState), /ARM/measured_cf (WrenchStamped:
the raw simulated sensor sample), /ARM/measured_cp and /ARM/setpoint_cp (PoseStamped,
in the dVRK's Large Needle Driver tool-tip frame: the model's `tip` pose times the
inverse of `dvrk_ros.tip_in_cp`) and /ARM/setpoint_js (JointState) every 10th tick,
/ARM/operating_state (crtk_msgs/OperatingState, is_homed always True) on change and at
10 Hz; subscribes /ARM/servo_jp (JointState, applied while ENABLED), /ARM/hold
(std_msgs/Empty) and /ARM/state_command (crtk_msgs/StringStamped "enable" / "disable").
measured_js and measured_cf carry one tick of the sim (joints and wrench of one instant,
the same stamp), each tick once, as the dVRK publishes them from its 1 kHz loop.
`--drop p` leaves out a fraction p of the measured_js / measured_cf pairs (seeded).
The tissue: `--stiffness K` N/m on the default organ, or `--phantom` placed as
`palpate run` places it. Domain: --domain, else ROS_DOMAIN_ID; network: CYCLONEDDS_URI.
Stamps are the wall clock. Prints READY once its endpoints exist; exits after
`--duration` s or when its parent goes away.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arm", default="PSM1")
    ap.add_argument("--namespace", default="/")
    ap.add_argument("--domain", type=int, default=None)
    ap.add_argument("--stiffness", type=float, default=0.0)
    ap.add_argument("--phantom", default=None)
    ap.add_argument("--organ-offset", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--duration", type=float, default=60.0)
    a = ap.parse_args(argv)

    import numpy as np

    import pinocchio as pin

    from hw_interfaces.transports import ros2_msgs as M
    from hw_interfaces.transports.dvrk_ros import tip_in_cp
    from hw_interfaces.transports.ros2_node import Ros2Node, ros_name

    from fakes.ros2_sim import SimTicks, paced, simulated_arm

    robot, sim, clock = simulated_arm("dvrk_psm", a.stiffness, a.phantom, a.organ_offset)
    ticks = SimTicks(sim)
    cp_in_tip = np.linalg.inv(tip_in_cp(robot.tip_radius))
    rng = np.random.default_rng(7)
    lock = threading.Lock()
    st = {"state": "DISABLED", "setpoint": robot.q_home.copy()}
    t0_wall = time.time() - clock.now()

    node = Ros2Node(a.domain)
    ns = ros_name(a.namespace, a.arm)
    pub = {leaf: node.publisher(f"{ns}/{leaf}", typ) for leaf, typ in (
        ("measured_js", M.JointState), ("measured_cf", M.WrenchStamped),
        ("measured_cp", M.PoseStamped), ("setpoint_cp", M.PoseStamped),
        ("setpoint_js", M.JointState), ("operating_state", M.OperatingState))}

    def publish_state() -> None:
        with lock:
            msg = M.OperatingState(M.header(time.time()), st["state"], True, False)
        pub["operating_state"].write(msg)

    def on_servo(msg, _writer) -> None:
        with lock:
            if st["state"] == "ENABLED" and len(msg.position) == robot.nq:
                st["setpoint"] = np.asarray(msg.position, dtype=float)
                sim.send_joint_command(st["setpoint"])

    def on_hold(_msg, _writer) -> None:
        with lock:
            sim.hold()

    def on_command(msg, _writer) -> None:
        cmd = msg.string.strip().lower()
        with lock:
            if cmd in ("enable", "disable"):
                sim.set_enabled(cmd == "enable")
                st["state"] = "ENABLED" if cmd == "enable" else "DISABLED"
        publish_state()

    node.subscribe(f"{ns}/servo_jp", M.JointState, on_servo)
    node.subscribe(f"{ns}/hold", M.Empty, on_hold)
    node.subscribe(f"{ns}/state_command", M.StringStamped, on_command)
    publish_state()
    print("READY", flush=True)

    names = list(robot.joint_names)

    def pose(q) -> M.Pose:
        """The dVRK's measured_cp of joints q (its tool-tip frame in the RCM base)."""
        T = robot.fk(q) @ cp_in_tip
        o = pin.Quaternion(T[:3, :3]).coeffs()  # x, y, z, w
        return M.Pose(M.Point(*T[:3, 3]), M.Quaternion(*o))

    try:
        for k in paced(clock, a.rate, a.duration):
            with lock:
                tick = ticks.fresh()
                q_sp = st["setpoint"].copy()
            h = None if tick is None else M.header(t0_wall + tick.t)  # None: no new sim tick
            if h is not None and (a.drop <= 0 or rng.random() >= a.drop):
                w = tick.wrench
                pub["measured_js"].write(M.JointState(h, names, tick.q.tolist(), tick.qd.tolist()))
                pub["measured_cf"].write(M.WrenchStamped(h, M.Wrench(M.Vector3(*w[:3]),
                                                                     M.Vector3(*w[3:]))))
            if h is not None and k % 10 == 0:
                pub["measured_cp"].write(M.PoseStamped(h, pose(tick.q)))
                pub["setpoint_cp"].write(M.PoseStamped(h, pose(q_sp)))
                pub["setpoint_js"].write(M.JointState(h, names, q_sp.tolist()))
            if k % 100 == 0:
                publish_state()  # 10 Hz, besides each change
    finally:
        if node.n_callback_errors:
            print(f"{node.n_callback_errors} callback errors, last: {node.last_callback_error!r}",
                  file=sys.stderr, flush=True)
        node.close()


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
