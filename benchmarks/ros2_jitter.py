"""Servo-loop command arrival over ROS 2 (backend "ros2", DDS via cyclonedds) beside ROS 1
(backend "ros", rospy over TCPROS), from the same run, at the dVRK's 1 kHz.

Per transport: the fake PSM node of that transport (tests/fakes/psm_node_ros2.py on the
loopback interface and a domain of its own; tests/fakes/psm_node.py on a roscore at
127.0.0.1) serves the arm, and a receiving node (this script with --record, a process
of its own) subscribes servo_jp and stamps each command's arrival (wall clock, in its
subscription callback). This process connects the dVRK adapter over the transport,
enables it and streams a hold (the same setpoint) at 1 kHz the way dry_run does
(absolute deadlines t0 + k T on a WallClock, measured_js, measured_cf, servo_jp, inside
clock.servo_section). Each command's header stamp (wall clock, taken in
send_joint_command) falls between the wall times just before and after that call, which
joins it to its deadline. Figure: arrival at the receiving node - deadline (s), p50 /
p99 / max over the commands received, and the share of commands received; beside it the
part spent on the wire (arrival - header stamp). Runs alternate ros2 and ros1; only the
peer of the transport under test runs during its run (the other's 1 kHz fake node would
take a core of this 2-core machine); figures are pooled over runs.

Target: p99 <= 100 us over ros2 (verdict printed; this is a shared 2-core machine:
report what is measured).

    .venv/bin/python benchmarks/ros2_jitter.py [--runs 2] [--seconds 3]
"""
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "transports")]
TARGET_P99 = 100e-6


# ---- the receiving node (--record) ------------------------------------------------------
def record(transport: str, out: str, domain: int) -> None:
    arrivals: list[tuple[float, float]] = []
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    if transport == "ros2":
        from hw_interfaces.transports import ros2_msgs as M
        from hw_interfaces.transports.ros2_node import Ros2Node
        node = Ros2Node(domain)
        node.subscribe("/PSM1/servo_jp", M.JointState,
                       lambda m, _w: arrivals.append((M.from_time(m.header.stamp), time.time())))
    else:
        from hw_interfaces.transports.dvrk_ros import import_rospy
        rospy = import_rospy()
        from sensor_msgs.msg import JointState
        rospy.init_node("jitter_recorder", anonymous=True, disable_signals=True)
        rospy.Subscriber("/PSM1/servo_jp", JointState,
                         lambda m: arrivals.append((m.header.stamp.to_sec(), time.time())),
                         queue_size=1000, tcp_nodelay=True)
    print("READY", flush=True)
    while not stop["now"]:
        time.sleep(0.05)
    np.save(out, np.array(arrivals).reshape(-1, 2))
    print("DONE", flush=True)
    os._exit(0)  # rospy / Cyclone threads need not be joined


# ---- the servo loop ---------------------------------------------------------------------
def stream(transport: str, domain: int, seconds: float, env: dict, tmp: Path, run: int):
    """(arrival - deadline (s) per received command, fraction received) for one run."""
    from ros2kit import tolerant_safety
    from hw_interfaces import connect
    from hw_interfaces.clock import servo_section
    out = tmp / f"{transport}-{run}.npy"
    rec = subprocess.Popen([sys.executable, __file__, "--record", transport, "--out", str(out),
                            "--domain", str(domain)], env=env, stdout=subprocess.PIPE, text=True)
    assert rec.stdout.readline().startswith("READY")
    opts = {"domain_id": domain} if transport == "ros2" else {"master_uri": env["ROS_MASTER_URI"]}
    arm = connect("dvrk_psm", backend=transport, safety=tolerant_safety("dvrk_psm"), **opts)
    try:
        with arm:
            time.sleep(0.5)  # both subscribers matched / connected
            clock, T = arm.clock, arm.period
            q, _ = arm.setpoint_js()
            n = int(seconds / T)
            deadline = np.empty(n)
            before, after = np.empty(n), np.empty(n)
            wall0 = time.time() - clock.now()
            with servo_section():
                t0 = clock.now() + T
                for k in range(n):
                    deadline[k] = t0 + k * T
                    clock.sleep_until(deadline[k])
                    arm.measured_js()
                    arm.measured_cf()
                    before[k] = time.time()
                    arm.servo_jp(q)
                    after[k] = time.time()
            time.sleep(0.3)  # the last commands arrive
    finally:
        rec.send_signal(signal.SIGTERM)
        try:
            rec.wait(timeout=10)
        except subprocess.TimeoutExpired:
            rec.kill()  # never left behind to write into a removed directory
            raise
    got = np.load(out)
    stamp, arrival = got[:, 0], got[:, 1]
    k = np.searchsorted(before, stamp, side="right") - 1
    ok = (k >= 0) & (after[np.clip(k, 0, n - 1)] >= stamp - 1e-6)
    late = arrival[ok] - (wall0 + deadline[k[ok]])
    return late, arrival[ok] - stamp[ok], ok.sum() / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--record", choices=("ros2", "ros"))
    ap.add_argument("--out")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=3.0)
    a = ap.parse_args()
    if a.record:
        return record(a.record, a.out, a.domain)

    import hw_interfaces.transports  # noqa: F401
    from fakes.ros import RosCore
    from ros2kit import NodeProcess, loopback_env
    figures = {"ros2": [], "ros": []}
    wire = {"ros2": [], "ros": []}
    received = {"ros2": [], "ros": []}
    with tempfile.TemporaryDirectory() as d, loopback_env() as dds:
        tmp = Path(d)
        dds = dds.other(60)
        ros = RosCore(tmp / "ros")
        os.environ["ROS_MASTER_URI"] = ros.uri
        try:
            for run in range(a.runs):
                for transport in (("ros2", "ros") if run % 2 == 0 else ("ros", "ros2")):
                    if transport == "ros2":
                        peer = NodeProcess(dds, "fakes.psm_node_ros2", duration=120)
                    else:
                        ros.start_node(duration=120)
                    try:
                        env = dds.env if transport == "ros2" else ros.env
                        late, w, frac = stream(transport, dds.domain_id, a.seconds, env, tmp, run)
                    finally:
                        if transport == "ros2":
                            peer.kill()
                        else:
                            ros.kill_node()
                    figures[transport].append(late)
                    wire[transport].append(w)
                    received[transport].append(frac)
        finally:
            ros.close()
    res = {}
    print(f"command arrival - deadline at the receiving node, dVRK 1 kHz, {a.runs} x "
          f"{a.seconds:.0f} s per transport, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}")
    for transport, label in (("ros2", "ROS 2 (DDS)"), ("ros", "ROS 1 (TCPROS)")):
        x = np.concatenate(figures[transport]) * 1e6
        w = np.concatenate(wire[transport]) * 1e6
        p50, p99, mx = np.percentile(x, 50), np.percentile(x, 99), x.max()
        w50, w99 = np.percentile(w, 50), np.percentile(w, 99)
        frac = float(np.mean(received[transport]))
        res[transport] = {"p50_us": round(float(p50), 1), "p99_us": round(float(p99), 1),
                          "max_us": round(float(mx), 1), "received": round(frac, 4),
                          "wire_p50_us": round(float(w50), 1), "wire_p99_us": round(float(w99), 1)}
        print(f"  {label:15s} p50 {p50:8.1f} us  p99 {p99:8.1f} us  max {mx:9.1f} us  "
              f"received {100 * frac:.1f} %   (on the wire: p50 {w50:.1f} us, p99 {w99:.1f} us)")
    ok = res["ros2"]["p99_us"] <= TARGET_P99 * 1e6
    print(f"target ros2 p99 <= {TARGET_P99 * 1e6:.0f} us: {'met' if ok else 'MISSED'} "
          f"(ros2 / ros1 p99 {res['ros2']['p99_us'] / res['ros']['p99_us']:.2f})")
    print(json.dumps({"benchmark": "ros2_jitter", "unit": "us", "ros2": res["ros2"],
                      "ros1": res["ros"], "target": "ros2 p99 <= 100", "pass": ok}))


if __name__ == "__main__":
    main()
