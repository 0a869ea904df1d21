"""What the robot sees of the servo loop: when each command reaches the backend.

Per platform (UR5 at 500 Hz, dVRK PSM and IREP at 1 kHz) a lifted palpation line
(robots.lift.lift_path; a smooth synthetic joint trajectory where lifting fails) is
streamed through adapter + safety layer + simulated backend on the wall clock, the
MCAP log on. The backend is wrapped so that every command is stamped (perf_counter,
and the servo thread's CPU clock) the moment it reaches the backend's
send_joint_command. Figures per run, over the streamed ticks:

- latency: arrival - the loop's own deadline for that tick (s);
- jitter: |arrival interval - T| (s), what a controller expecting one command per period
  sees; p50 / p99 / max of both;
- rate: ticks per second of arrivals (a loop that drifts shows it here);
- CPU per tick of the servo thread, its sleep-then-spin included (thread_time between
  the first and the last arrival), and that as a share of the period;
- the same latency and jitter net of the time spent inside the backend's reads between
  the deadline and the arrival: the simulated backend runs the controller's tick
  (dynamics, contact, safety monitor, log) lazily in the first read after a tick
  boundary, in the servo thread, so a tick still due at the deadline delays the arrival by
  its cost (~80-100 us); a real backend's read returns the latest packet. Both loops
  deliver the due ticks while they wait, so only a boundary within about a tick's cost
  before the deadline still lands there. The targets are judged on the raw figures; the
  net ones say how much of the jitter is the simulator's.

Ours: hw_interfaces.dryrun.dry_run on a WallClock (deadlines phase-locked half a control
period after the backend's ticks, a late wake-up starting the next period and taken back
5 us a tick, so the rate stays the controller's; slept in slices of <= 0.5 ms to 0.3 ms
before the deadline, then a spin), each command sent first thing at its deadline,
prepared (reads, every safety check) in the cycle before.
Anchor, at its best: the same adapter set-up and per-tick work in the same structure, as
ur_rtde's own servoJ examples are written (the command first after the wait, the next
one computed after it): servo_checked of the command checked last cycle, then
measured_js, measured_cf and check_servo_jp of the next sample, inside the same
clock.servo_section, the backend's due ticks delivered while waiting as ours does (after
the sleep and every 20 us of the spin: SafetyLayer.deliver_ticks; ur_rtde's receive
thread does that work off the servo thread), paced by ur_rtde's initPeriod / waitPeriod
loop on Linux (RTDEUtility::waitPeriod): the cycle starts when the last wait returned, one
absolute sleep (Python's time.sleep is clock_nanosleep with TIMER_ABSTIME) to the cycle
end minus 300 us minus the time the cycle's work took, then a spin to the cycle end
(its own deadline). Runs alternate ours and the anchor (order rotated); per figure the
median over runs; the comparison with the anchor is the mean of the paired differences
of p99 jitter (run i of ours against run i of the anchor, adjacent in time) with its
standard error, because the p99 of one run swings by several times between runs on
this VM. Both run with SCHED_FIFO when the process may ask for it (--no-rt:
never).

Beside it: the CPU of the loop body alone (on a simulated clock, nothing waits) and the
per-tick cost of the tick guards (ForceGuard, DepthAdmittance), as before.

A stall probe (benchmarks/_timing.py::StallProbe: a separate process at SCHED_FIFO
priority 1 that sleeps 1 ms at a time) records the largest stall the machine imposed during
each run, so a run stopped on stale data can be told apart: a probe stall as long as the
data's age is the host's, not the loop's. It is printed per platform and beside every
failed run; the verdicts do not use it.

Targets per platform: p99 arrival jitter <= 100 us at 1 kHz and <= 200 us at 500 Hz,
at least level with the waitPeriod anchor (ours' p99 jitter <= the anchor's), every run
completed; the CPU share is reported.

    .venv/bin/python benchmarks/servo_loop.py [--quick] [--runs 3] [--seconds 4] [--no-rt]
"""
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import argparse  # noqa: E402
import gc  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from _timing import StallProbe, load_average  # noqa: E402
from _verdict import check, finish, paired  # noqa: E402
from hw_interfaces import DepthAdmittance, ForceGuard, HardwareError, SimClock, WallClock, connect, dry_run  # noqa: E402
from hw_interfaces.backend import BackendWrapper  # noqa: E402
from hw_interfaces.clock import request_realtime_priority, servo_section  # noqa: E402
from hw_interfaces.dryrun import resample  # noqa: E402
from hw_interfaces.platforms import make_backend  # noqa: E402

PLATFORMS = ("ur5", "dvrk_psm", "irep")
JITTER_TARGET = {500.0: 200e-6, 1000.0: 100e-6}      # p99 arrival jitter (s) by servo rate
SLACK = 300e-6                                        # ur_rtde's SLACK_TIME_IN_MICROS


class UniformTissue:
    def __init__(self, k: float) -> None:
        self.k = k

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return np.full(len(uv), self.k)


class StampingClock(WallClock):
    """A WallClock that remembers the deadline it last slept to (clock seconds)."""

    last_target = float("nan")

    def sleep_until(self, t: float, poll=None) -> None:
        self.last_target = t
        super().sleep_until(t, poll)


class ArrivalRecorder(BackendWrapper):
    """Stamps every command as it reaches the backend: perf_counter, the caller's thread CPU
    time, the deadline the loop was keeping (the clock's last target, perf_counter s), and
    the wall time spent inside the backend's own reads between that deadline and the
    arrival (the simulated controller's tick runs there, in the caller's thread)."""

    def __init__(self, inner, clock: StampingClock) -> None:
        super().__init__(inner)
        self.stamp_clock = clock
        self.arrival, self.cpu, self.deadline, self.inside = [], [], [], []
        self._reads: list[tuple[float, float]] = []   # (start, duration) since the last command

    def read_state(self, timeout: float = 0.1):
        t0 = time.perf_counter()
        try:
            return self.inner.read_state(timeout)
        finally:
            self._reads.append((t0, time.perf_counter() - t0))

    def read_wrench(self, timeout: float = 0.1):
        t0 = time.perf_counter()
        try:
            return self.inner.read_wrench(timeout)
        finally:
            self._reads.append((t0, time.perf_counter() - t0))

    def send_joint_command(self, q: np.ndarray) -> None:
        self.arrival.append(time.perf_counter())
        self.cpu.append(time.thread_time())
        dl = self.stamp_clock._t0 + self.stamp_clock.last_target
        self.deadline.append(dl)
        self.inside.append(sum(d for t0, d in self._reads if t0 >= dl))
        self._reads = []
        self.inner.send_joint_command(q)


def trajectory(platform: str, seconds: float):
    """A lifted palpation line across the chart centre, else a smooth synthetic one, at the
    platform's servo rate and at most `seconds` long. Returns (trajectory, source, servo rate Hz)."""
    arm = connect(platform)
    r, T = arm.robot, arm.period
    src = "lift_path"
    try:
        from robots.lift import lift_path
        e = np.array(arm.scene.surface.extent)
        tr = lift_path(r, arm.scene, np.array([[0.3, 0.5], [0.7, 0.5]]) * e, depth=0.002, speed=0.01)
        t, q = tr.t, tr.q
    except Exception as exc:  # noqa: BLE001 - report and fall back
        src = f"synthetic ({type(exc).__name__})"
        t = np.arange(int(seconds / T) + 1) * T
        amp = np.minimum(0.01 * (r.q_max - r.q_min), 0.2 * r.v_max / (np.pi * 0.5))
        q = r.q_home + amp * (1 - np.cos(2 * np.pi * 0.5 * t))[:, None] / 2
    finally:
        rate = float(arm.servo_rate)
        arm.close()
    if abs(np.diff(t[:2])[0] - T) > 1e-9:
        q = resample(t, q, T)
        t = t[0] + T * np.arange(len(q))
    m = min(len(t), int(seconds / T) + 1)
    return SimpleNamespace(t=t[:m], q=q[:m]), src, rate


def _arm(platform: str, log_path: str):
    """An adapter over the simulated backend on a StampingClock, its commands recorded."""
    from robots.load import load_robot
    from robots.scene import Scene
    robot = load_robot(platform)
    scene = Scene.default(robot)
    clock = StampingClock()
    tissue = UniformTissue(400.0)
    rec = ArrivalRecorder(make_backend(platform, "sim", robot, clock=clock, scene=scene, tissue=tissue), clock)
    return connect(platform, backend=rec, tissue=tissue, scene=scene, robot=robot, log=log_path), rec


def wait_period(t_cycle_start: float, dt: float, poll, poll_interval: float) -> None:
    """ur_rtde's RTDEUtility::waitPeriod on Linux (perf_counter is CLOCK_MONOTONIC), calling
    `poll` after its sleep and every `poll_interval` of its spin, as WallClock.sleep_until."""
    app = time.perf_counter() - t_cycle_start
    if app < dt:
        end = t_cycle_start + int(dt * 1000) / 1000.0
        rest = end - (SLACK + app) - time.perf_counter()
        if rest > 0:
            time.sleep(rest)
            poll()
        next_poll = 0.0
        while (now := time.perf_counter()) < end:
            if now >= next_poll:
                poll()
                next_poll = time.perf_counter() + poll_interval


def waitperiod_run(arm, rec: ArrivalRecorder, traj) -> int:
    """The anchor loop as ur_rtde's servoJ examples are written: initPeriod, the command
    first (checked last cycle), then the next one prepared (reads and every safety check),
    waitPeriod, delivering the backend's due ticks while it waits as ours does. Returns
    the ticks streamed."""
    q, T, clock = traj.q, arm.period, arm.clock
    arm.move_jp(q[0]).wait()
    gc.collect()
    with servo_section():
        arm.measured_js()
        arm.measured_cf()
        nxt = arm.check_servo_jp(q[0])
        t_start = deadline = time.perf_counter()
        for k in range(len(q)):
            clock.last_target = deadline - clock._t0         # the end of the last cycle: this tick's deadline
            arm.servo_checked(nxt)
            if k + 1 < len(q):
                arm.measured_js()
                arm.measured_cf()
                nxt = arm.check_servo_jp(q[k + 1])
            wait_period(t_start, T, arm.safety.deliver_ticks, clock.poll_interval)
            deadline = t_start + int(T * 1000) / 1000.0
            t_start = time.perf_counter()
    arm.hold()
    return len(q)


def figures(rec: ArrivalRecorder, m: int, T: float) -> dict:
    """Latency, jitter, rate and CPU of the last m arrivals (the stream); "net_" figures
    with the time spent inside the simulated backend's reads taken out."""
    a = np.array(rec.arrival[-m:])
    net = a - np.array(rec.inside[-m:])
    dl = np.array(rec.deadline[-m:])
    lat, jit, net_jit = a - dl, np.abs(np.diff(a) - T), np.abs(np.diff(net) - T)
    cpu = (rec.cpu[-1] - rec.cpu[-m]) / (m - 1)
    pct = lambda x, p: float(np.percentile(x, p))  # noqa: E731
    return {"latency_p50": pct(lat, 50), "latency_p99": pct(lat, 99), "latency_max": float(lat.max()),
            "jitter_p50": pct(jit, 50), "jitter_p99": pct(jit, 99), "jitter_max": float(jit.max()),
            "net_latency_p99": pct(net - dl, 99), "net_jitter_p99": pct(net_jit, 99),
            "sim_read_p50": pct(np.array(rec.inside[-m:]), 50),
            "rate_hz": (m - 1) / (a[-1] - a[0]), "cpu_per_tick": cpu, "cpu_share": cpu / T}


def one_run(platform: str, traj, side: str, log_dir: str, i: int, probe: StallProbe):
    """One streamed run of `traj`, ours (dry_run) or the anchor: its figures (or None), and
    the stall probe's largest oversleep (s) during the run."""
    arm, rec = _arm(platform, os.path.join(log_dir, f"{platform}_{side}_{i}.mcap"))
    probe.reset()
    why = None
    try:
        with arm:
            if side == "ours":
                rep = dry_run(arm, traj)
                m, ok = rep.n_ticks, rep.ok and rep.completed
                if not ok:
                    why = (f"ended after {m} of {len(traj.q)} ticks: "
                           f"{rep.stop.cause if rep.stop is not None else 'not completed'}")
            else:
                m, ok = waitperiod_run(arm, rec, traj), True
    except HardwareError as exc:
        m, ok, why = 0, False, f"failed: {type(exc).__name__}: {exc}"
    stall = probe.worst()
    if why is not None:
        print(f"  {platform} {side}: run {i} {why} (the stall probe saw the machine stall up to "
              f"{stall * 1e3:.1f} ms during the run)")
    return (dict(figures(rec, m, arm.period), completed=bool(ok), ticks=m) if m >= 3 else None), stall


def tick_cost(platform: str, traj, log_dir: str, n_max: int = 3000) -> float:
    """Median CPU s of the dry run's loop body per tick on a simulated clock (nothing waits),
    log on, collector off; the GIL switch interval the default 5 ms (a loop that never
    sleeps would otherwise hand the lock to the log writer several times a tick)."""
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
            t0 = clock.now() + T
            for k in range(len(q)):
                c0 = time.thread_time()
                clock.sleep_until(t0 + k * T)
                arm.servo_jp(q[k])
                arm.measured_js()
                arm.measured_cf()
                cpu[k] = time.thread_time() - c0
        finally:
            sys.setswitchinterval(switch)
            gc.enable()
        arm.hold()
    return float(np.median(cpu))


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
    return (min(timeit.repeat(run_fg, number=reps, repeat=5)) / (reps * m),
            min(timeit.repeat(run_adm, number=reps, repeat=5)) / (reps * m))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one short run per side (smoke run)")
    ap.add_argument("--runs", type=int, default=5, help="runs per side, interleaved in pairs")
    ap.add_argument("--seconds", type=float, default=4.0, help="trajectory length per run")
    ap.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO priority")
    a = ap.parse_args()
    rt = False if a.no_rt else request_realtime_priority()
    print(f"SCHED_FIFO real-time priority: {'on' if rt else 'off'}; load average {load_average()} on "
          f"{os.cpu_count()} cores")
    runs, seconds = (1, 0.5) if a.quick else (a.runs, a.seconds)
    out, verdicts = {}, []
    with tempfile.TemporaryDirectory() as d, StallProbe(realtime=rt) as probe:
        for platform in PLATFORMS:
            traj, src, rate = trajectory(platform, seconds)
            res = {"ours": [], "waitperiod": []}
            stalls = {"ours": [], "waitperiod": []}
            for i in range(runs):
                for side in (("ours", "waitperiod") if i % 2 == 0 else ("waitperiod", "ours")):
                    fig_i, stall = one_run(platform, traj, side, d, i, probe)
                    res[side].append(fig_i)
                    stalls[side].append(stall)
            fig = {"nominal_rate": rate, "trajectory": src, "ticks": len(traj.q)}
            for side, rs in res.items():
                good = [r for r in rs if r is not None]
                fig[side] = ({k: float(np.median([r[k] for r in good])) for k in good[0] if k not in
                              ("completed", "ticks")} if good else None)
                fig[f"{side}_completed"] = len(good) == len(rs) and all(r["completed"] for r in good)
                fig[f"{side}_machine_stall_max"] = float(np.max(stalls[side]))
            pairs = [(o, w) for o, w in zip(res["ours"], res["waitperiod"]) if o is not None and w is not None]
            fig["jitter_p99_paired"] = paired([o["jitter_p99"] for o, _ in pairs], [w["jitter_p99"] for _, w in pairs])
            fig["tick_work_cpu"] = tick_cost(platform, traj, d)
            fig["force_guard_cpu"], fig["admittance_cpu"] = guard_cost(platform, traj)
            out[platform] = fig
            o, w = fig["ours"], fig["waitperiod"]
            target = JITTER_TARGET[rate]
            for side, f in (("ours", o), ("waitperiod", w)):
                if f is None:
                    print(f"{platform:9s} {side}: every run failed")
                    continue
                print(f"{platform:9s} {rate:5.0f} Hz {side:10s} arrivals: latency p50 {f['latency_p50'] * 1e6:6.1f} "
                      f"p99 {f['latency_p99'] * 1e6:6.1f} max {f['latency_max'] * 1e6:7.1f} us | jitter p50 "
                      f"{f['jitter_p50'] * 1e6:6.1f} p99 {f['jitter_p99'] * 1e6:6.1f} max {f['jitter_max'] * 1e6:7.1f} "
                      f"us | rate {f['rate_hz']:8.2f} Hz | servo thread CPU {f['cpu_per_tick'] * 1e6:6.1f} us/tick "
                      f"({f['cpu_share'] * 100:4.1f} % of the period, spin included) | net of the simulated "
                      f"controller's tick in the reads (median {f['sim_read_p50'] * 1e6:.0f} us): latency p99 "
                      f"{f['net_latency_p99'] * 1e6:.1f}, jitter p99 {f['net_jitter_p99'] * 1e6:.1f} us")
            print(f"{'':9s} loop body alone {fig['tick_work_cpu'] * 1e6:.1f} us CPU/tick; guards: force "
                  f"{fig['force_guard_cpu'] * 1e6:.2f} us, admittance {fig['admittance_cpu'] * 1e6:.2f} us [{src}]")
            verdicts.append(check(f"{platform} p99 arrival jitter (ours)", o and o["jitter_p99"], "<=", target, "s"))
            dp = fig["jitter_p99_paired"]
            if dp["n"]:
                print(f"{'':9s} p99 jitter ours - anchor, paired over {dp['n']} interleaved pairs: "
                      f"{dp['diff'] * 1e6:+.1f} ± {dp['se'] * 1e6:.1f} us (se)")
            verdicts.append(check(f"{platform} ours p99 jitter - waitPeriod anchor's (mean paired)",
                                  dp["diff"] if dp["n"] else None, "<=", 0.0, "s",
                                  note=f"se {dp['se']:.2g} s, n = {dp['n']}" if dp["n"] else ""))
            print(f"{'':9s} largest machine stall the probe saw during a run: ours "
                  f"{fig['ours_machine_stall_max'] * 1e3:.2f} ms, anchor {fig['waitperiod_machine_stall_max'] * 1e3:.2f} ms")
            verdicts.append(check(f"{platform} every run of ours completed", fig["ours_completed"], "is", True,
                                  note=f"largest machine stall seen by the probe process during a run of ours "
                                       f"{fig['ours_machine_stall_max'] * 1e3:.1f} ms"))
    worst = max(PLATFORMS, key=lambda p: (out[p]["ours"] or {"jitter_p99": np.inf})["jitter_p99"])
    wo, ww = out[worst]["ours"], out[worst]["waitperiod"]
    finish({"benchmark": "servo_loop", "ours": wo and wo["jitter_p99"], "anchor": ww and ww["jitter_p99"],
            "unit": "s (p99 arrival jitter, worst platform)",
            "ratio": (ww["jitter_p99"] / max(wo["jitter_p99"], 1e-9)) if wo and ww else None,
            "anchor_name": "ur_rtde waitPeriod loop, same per-tick work", "worst_platform": worst,
            "sched_fifo": rt, "runs": runs, "seconds": seconds, "load_average": load_average(),
            "target": "p99 arrival jitter <= 100 us at 1 kHz, <= 200 us at 500 Hz, <= the waitPeriod anchor's",
            "platforms": out}, verdicts)


if __name__ == "__main__":
    main()
