"""A fake ur_robot_driver on ROS 2: its joint, wrench and command topics over DDS
(cyclonedds), backed by the simulated UR5.

    PYTHONPATH=<repo>:<repo>/tests python -m fakes.ur_node_ros2 [--namespace /]
        [--domain N] [--stiffness 0 | --phantom NAME|FILE.csv [--organ-offset DX DY DZ]]
        [--rate 500] [--drop 0.0] [--program-stopped] [--duration 60]

Publishes /joint_states (sensor_msgs/JointState, the joints in alphabetical order as a
joint_state_broadcaster may list them, so that a client must map them by name),
/force_torque_sensor_broadcaster/wrench (WrenchStamped, the raw simulated sensor
sample, frame "tool0") and /io_and_status_controller/robot_program_running (std_msgs/Bool,
10 Hz); subscribes /forward_position_controller/commands (std_msgs/Float64MultiArray in
the controller's joint order, the model's; applied while the program runs).
`--program-stopped`: the External Control program is not running (commands ignored).
joint_states and the wrench carry one tick of the sim each (one instant, one stamp), as
the controller manager's broadcasters publish them from one update.
`--drop p` leaves out a fraction p of the joint_states / wrench pairs (seeded).
Domain: --domain, else ROS_DOMAIN_ID; network: CYCLONEDDS_URI. Stamps are the wall
clock. Prints READY once its endpoints exist; exits after `--duration` s or when its
parent goes away.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--namespace", default="/")
    ap.add_argument("--domain", type=int, default=None)
    ap.add_argument("--stiffness", type=float, default=0.0)
    ap.add_argument("--phantom", default=None)
    ap.add_argument("--organ-offset", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--program-stopped", action="store_true")
    ap.add_argument("--duration", type=float, default=60.0)
    a = ap.parse_args(argv)

    import numpy as np

    from hw_interfaces.transports import ros2_msgs as M
    from hw_interfaces.transports.ros2_node import Ros2Node, ros_name

    from fakes.ros2_sim import SimTicks, paced, simulated_arm

    robot, sim, clock = simulated_arm("ur5", a.stiffness, a.phantom, a.organ_offset)
    ticks = SimTicks(sim)
    running = not a.program_stopped
    sim.set_enabled(running)  # powered on, brakes released while the program runs
    rng = np.random.default_rng(11)
    lock = threading.Lock()
    t0_wall = time.time() - clock.now()

    node = Ros2Node(a.domain)
    ns = ros_name(a.namespace)
    def topic(name: str) -> str:
        return ros_name(ns, name)

    pub_js = node.publisher(topic("joint_states"), M.JointState)
    pub_ft = node.publisher(topic("force_torque_sensor_broadcaster/wrench"), M.WrenchStamped)
    pub_run = node.publisher(topic("io_and_status_controller/robot_program_running"), M.Bool)

    def on_command(msg, _writer) -> None:
        with lock:
            if running and len(msg.data) == robot.nq:
                sim.send_joint_command(np.asarray(msg.data, dtype=float))

    node.subscribe(topic("forward_position_controller/commands"), M.Float64MultiArray,
                   on_command)
    pub_run.write(M.Bool(running))
    print("READY", flush=True)

    names = list(robot.joint_names)
    order = sorted(range(len(names)), key=lambda i: names[i])  # alphabetical
    try:
        for k in paced(clock, a.rate, a.duration):
            with lock:
                tick = ticks.fresh()
            if tick is not None and (a.drop <= 0 or rng.random() >= a.drop):
                w = tick.wrench
                pub_js.write(M.JointState(M.header(t0_wall + tick.t, ""), [names[i] for i in order],
                                          tick.q[order].tolist(), tick.qd[order].tolist(),
                                          [0.0] * len(order)))
                pub_ft.write(M.WrenchStamped(M.header(t0_wall + tick.t, "tool0"),
                                             M.Wrench(M.Vector3(*w[:3]), M.Vector3(*w[3:]))))
            if k % int(a.rate / 10) == 0:
                pub_run.write(M.Bool(running))
    finally:
        if node.n_callback_errors:
            print(f"{node.n_callback_errors} callback errors, last: {node.last_callback_error!r}",
                  file=sys.stderr, flush=True)
        node.close()


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
