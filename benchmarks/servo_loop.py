"""Servo-loop timing of the dry run (hardware in the loop) per platform.

Runs a lifted palpation trajectory (robots.lift.lift_path; a synthetic smooth joint
trajectory where lifting fails) through adapter + safety layer + simulated backend on
the wall clock at the platform's servo rate (500 Hz UR5, 1 kHz dVRK PSM and IREP), with
the MCAP log on, and reports the achieved rate and the period error |dt - T| (p50, p99,
max). Anchor, same run: the same loop paced by one time.sleep per tick alone (no
slicing, no final spin).
Target: the nominal rate held and p99 period error < 0.5 ms.

Beside the jitter (which other load on the machine moves), the CPU cost of one tick is
measured directly: the loop body of the dry run (servo_jp, measured_js, measured_cf, one
simulated control tick with the safety monitor and the log) on a simulated clock, so
nothing waits; the median over the ticks of the servo thread's CPU time, and the log
writer thread's CPU time per tick (the two share the interpreter lock). The per-tick
cost of the tick guards (hw_interfaces.guards: ForceGuard, DepthAdmittance with a nonzero
offset) is timed apart with timeit on the same trajectory (best of 5).

    .venv/bin/python benchmarks/servo_loop.py [--quick] [--runs N] [--seconds S]
"""
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from hw_interfaces import (DepthAdmittance, ForceGuard, HardwareError, SimClock,  # noqa: E402
                           WallClock, connect, dry_run)
from hw_interfaces.clock import request_realtime_priority  # noqa: E402
from hw_interfaces.dryrun import resample  # noqa: E402


class UniformTissue:
    def __init__(self, k: float) -> None:
        self.k = k

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return np.full(len(uv), self.k)


def trajectory(platform: str, seconds: float):
    """A lifted palpation line across the chart centre, else a smooth synthetic one, at
    the platform's servo rate and at most `seconds` long. Returns (trajectory, source)."""
    arm = connect(platform)
    r, T = arm.robot, arm.period
    src = "lift_path"
    try:
        from robots.lift import lift_path
        e = np.array(arm.scene.surface.extent)
        tr = lift_path(r, arm.scene, np.array([[0.3, 0.5], [0.7, 0.5]]) * e, depth=0.002,
                       speed=0.01)
        t, q = tr.t, tr.q
    except Exception as exc:  # noqa: BLE001 - report and fall back
        src = f"synthetic ({type(exc).__name__})"
        t = np.arange(int(seconds / T) + 1) * T
        amp = np.minimum(0.01 * (r.q_max - r.q_min), 0.2 * r.v_max / (np.pi * 0.5))
        q = r.q_home + amp * (1 - np.cos(2 * np.pi * 0.5 * t))[:, None] / 2
    finally:
        arm.close()
    if abs(np.diff(t[:2])[0] - T) > 1e-9:
        q = resample(t, q, T)
        t = t[0] + T * np.arange(len(q))
    m = min(len(t), int(seconds / T) + 1)
    return SimpleNamespace(t=t[:m], q=q[:m]), src


def one_run(platform: str, traj, clock: WallClock, log_dir: str):
    """One dry run of `traj` on `clock` (the DryRunReport, or None if it failed before
    streaming)."""
    arm = connect(platform, tissue=UniformTissue(400.0), clock=clock,
                  log=os.path.join(log_dir, f"{platform}_{clock.spin_margin}.mcap"))
    try:
        with arm:
            return dry_run(arm, traj)
    except HardwareError as exc:  # e.g. homing or the approach move stopped by a stall
        print(f"  {platform}: run failed before streaming: {type(exc).__name__}: {exc}")
        return None


def tick_cost(platform: str, traj, log_dir: str, n_max: int = 3000) -> tuple[float, float]:
    """(median CPU s of the servo thread per tick, log writer CPU s per tick): the dry
    run's loop body over (up to `n_max` samples of) `traj` on a simulated clock, with the
    log on and the garbage collector off. The GIL switch interval is the default 5 ms (not
    the dry run's 0.1 ms): a loop that never sleeps would otherwise hand the lock to the
    writer thread several times a tick, and each handoff costs both threads CPU that a
    paced loop, which sleeps most of the period while the writer works, does not pay."""
    arm = connect(platform, tissue=UniformTissue(400.0), clock=SimClock(),
                  log=os.path.join(log_dir, f"{platform}_cost.mcap"))
    with arm:
        q = traj.q[:n_max]
        arm.move_jp(q[0]).wait()
        clock, T = arm.clock, arm.period
        cpu = np.empty(len(q))
        gc.collect()
        gc.disable()
        switch = sys.getswitchinterval()
        sys.setswitchinterval(5e-3)
        try:
            arm.log.flush()
            w0 = arm.log.writer_cpu_time
            t0 = clock.now() + T
            for k in range(len(q)):
                c0 = time.thread_time()
                clock.sleep_until(t0 + k * T)
                arm.servo_jp(q[k])
                arm.measured_js()
                arm.measured_cf()
                cpu[k] = time.thread_time() - c0
            arm.log.flush()
            writer = (arm.log.writer_cpu_time - w0) / len(q)
        finally:
            sys.setswitchinterval(switch)
            gc.enable()
        arm.hold()
    return float(np.median(cpu)), writer


def guard_cost(platform: str, traj, n: int = 20000) -> tuple[float, float]:
    """(ForceGuard.command s, DepthAdmittance.command s) per tick, best of 5 timeit runs
    over the trajectory's ticks, the force above the admittance's target (offset > 0)."""
    import timeit
    arm = connect(platform)
    try:
        r, T = arm.robot, arm.period
        q = traj.q[: min(len(traj.q), 2000)]
        nrm = np.tile(-r.fk(q[0])[:3, 2], (len(q), 1))
    finally:
        arm.close()
    fg = ForceGuard(nrm, 1e9, active=np.ones(len(q), bool))
    adm = DepthAdmittance(r, q, nrm, 1.0, max_offset=0.002, max_rate=0.002, period=T)
    w = np.r_[1.5 * nrm[0], 0.0, 0.0, 0.0]
    m = len(q)

    def run_fg():
        for k in range(m):
            fg.command(k, q[k], w)

    def run_adm():
        adm.reset()
        for k in range(m):
            adm.command(k, q[k], w)
    reps = max(1, n // m)
    t_fg = min(timeit.repeat(run_fg, number=reps, repeat=5)) / (reps * m)
    t_adm = min(timeit.repeat(run_adm, number=reps, repeat=5)) / (reps * m)
    return t_fg, t_adm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short smoke run")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=4.0, help="trajectory length per run")
    ap.add_argument("--no-rt", action="store_true",
                    help="do not ask for SCHED_FIFO priority (time-sharing scheduler)")
    a = ap.parse_args()
    rt = False if a.no_rt else request_realtime_priority()
    print(f"SCHED_FIFO real-time priority: {'on' if rt else 'off'}; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    runs, seconds = (1, 0.2) if a.quick else (a.runs, a.seconds)
    out = {}
    ok_all = True
    with tempfile.TemporaryDirectory() as d:
        for platform in ("ur5", "dvrk_psm", "irep"):
            traj, src = trajectory(platform, seconds)
            ours, anchor = [], []
            for _ in range(runs):
                ours.append(one_run(platform, traj, WallClock(), d))  # sleep in slices, spin
                anchor.append(one_run(platform, traj, WallClock(spin_margin=0.0,
                                                                max_sleep=math.inf), d))
            tick_cpu, log_cpu = tick_cost(platform, traj, d)
            fg_cpu, adm_cpu = guard_cost(platform, traj)
            n_failed = sum(x is None for x in ours)
            ours = [x for x in ours if x is not None]
            anchor = [x for x in anchor if x is not None]
            if not ours or not anchor:
                print(f"{platform:9s} every run failed")
                out[platform] = {"pass": False, "achieved_rate": 0.0, "period_error_p50": np.inf,
                                 "period_error_p99": np.inf, "period_error_max": np.inf,
                                 "anchor_period_error_p99": np.inf}
                ok_all = False
                continue
            med = lambda reps, k: float(np.median([getattr(x, k) for x in reps]))  # noqa: E731
            fig = {k: med(ours, k) for k in ("achieved_rate", "period_error_p50",
                                             "period_error_p99", "period_error_max",
                                             "max_tracking_error", "max_tip_error", "max_force")}
            fig["anchor_period_error_p99"] = med(anchor, "period_error_p99")
            fig["ratio"] = fig["anchor_period_error_p99"] / max(fig["period_error_p99"], 1e-9)
            fig["nominal_rate"] = ours[0].nominal_rate
            fig["completed"] = all(x.ok for x in ours) and n_failed == 0
            fig["trajectory"] = src
            fig["tick_cpu"], fig["log_cpu"] = tick_cpu, log_cpu
            fig["force_guard_cpu"], fig["admittance_cpu"] = fg_cpu, adm_cpu
            fig["pass"] = bool(fig["completed"]
                               and abs(fig["achieved_rate"] / fig["nominal_rate"] - 1) < 0.01
                               and fig["period_error_p99"] < 5e-4)
            ok_all &= fig["pass"]
            out[platform] = fig
            print(f"{platform:9s} {fig['nominal_rate']:6.0f} Hz nominal: achieved "
                  f"{fig['achieved_rate']:8.2f} Hz, period error p50 "
                  f"{fig['period_error_p50'] * 1e6:6.1f} us, p99 {fig['period_error_p99'] * 1e6:6.1f} us, "
                  f"max {fig['period_error_max'] * 1e6:7.1f} us | anchor (sleep only) p99 "
                  f"{fig['anchor_period_error_p99'] * 1e6:6.1f} us, ratio {fig['ratio']:.1f} | "
                  f"tick CPU {tick_cpu * 1e6:5.1f} us + log writer {log_cpu * 1e6:5.1f} us "
                  f"(guards: force {fg_cpu * 1e6:.2f} us, admittance {adm_cpu * 1e6:.2f} us) | "
                  f"tracking {fig['max_tracking_error']:.2e}, tip {fig['max_tip_error'] * 1e3:.3f} mm, "
                  f"force {fig['max_force']:.2f} N [{src}] {'PASS' if fig['pass'] else 'FAIL'}")
    worst = max(out.values(), key=lambda f: f["period_error_p99"])
    print(json.dumps({
        "benchmark": "servo_loop", "ours": worst["period_error_p99"],
        "anchor": worst["anchor_period_error_p99"], "unit": "s (p99 period error, worst platform)",
        "ratio": worst["anchor_period_error_p99"] / max(worst["period_error_p99"], 1e-9),
        "target": "nominal rate (500 Hz UR5, 1 kHz PSM/IREP) and p99 period error < 0.5 ms",
        "pass": bool(ok_all), "sched_fifo": rt, "load_average": os.getloadavg()[0],
        "platforms": {p: {"rate_hz": f["achieved_rate"], "p50_s": f["period_error_p50"],
                          "p99_s": f["period_error_p99"], "max_s": f["period_error_max"],
                          "anchor_p99_s": f["anchor_period_error_p99"],
                          "tick_cpu_s": f.get("tick_cpu"), "log_cpu_s": f.get("log_cpu"),
                          "force_guard_cpu_s": f.get("force_guard_cpu"),
                          "admittance_cpu_s": f.get("admittance_cpu"),
                          "pass": f["pass"]}
                      for p, f in out.items()}}))


if __name__ == "__main__":
    main()
