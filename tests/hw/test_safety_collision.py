"""The safety layer's collision check: a command that brings a robot link to a scene body
is refused and held (CollisionStop), and the bound that spares most full distance
computations never lets a command past the limit (checked against brute force)."""
from __future__ import annotations

import coal
import numpy as np
import pytest

from hw_interfaces import CollisionStop, OperatingState, SafetyConfig, connect, dry_run, read_log
from robots import Scene, lift_path, load_robot
from robots.collision import DistanceModel
from robots.scene import Obstacle

from hwkit import ik_position, quintic_trajectory
from limitkit import record_commands


def _block_beside_the_tip(robot, offset=0.02, size=0.01):
    """Scene.default plus a cube `offset` (m) from the home tip along base x."""
    base = Scene.default(robot)
    pose = np.eye(4)
    pose[:3, 3] = robot.fk(robot.q_home)[:3, 3] + [offset, 0.0, 0.0]
    return Scene(base.surface, [*base.obstacles, Obstacle("block", coal.Box(size, size, size), pose)],
                 margin=base.margin)


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm"])
def test_a_command_into_an_obstacle_is_refused_and_held(platform, tmp_path):
    robot = load_robot(platform)
    scene = _block_beside_the_tip(robot)
    with connect(platform, robot=robot, scene=scene, log=tmp_path / "log.mcap") as arm:
        rec = record_commands(arm)
        goal = ik_position(robot, robot.q_home, robot.fk(robot.q_home)[:3, 3] + [0.03, 0.0, 0.0])
        rep = dry_run(arm, quintic_trajectory(robot.q_home, goal, robot, arm.period, 0.2))
        assert isinstance(rep.stop, CollisionStop) and "block" in rep.stop.message
        assert arm.operating_state is OperatingState.FAULT
        n = len(rec.t)
        arm.clock.sleep(0.2)
        arm.measured_js()
        assert len(rec.t) == n
    d = [scene.min_distance(robot, q) for q in rec.q]
    assert min(d) >= 0.0                                # none that touched reached the arm
    assert min(d) < 0.002                               # ... and the stream did come close
    assert "collision" in read_log(tmp_path / "log.mcap")[f"/{arm.spec.arm_name}/safety"]["cause"].tolist()


@pytest.mark.parametrize("platform", ["ur5", "dvrk_psm"])
def test_the_bound_never_skips_a_command_past_the_limit(platform):
    """A random walk of commands from a probe top, the limit the walk's lower quartile of
    the brute-force distance so that a quarter of the commands are past it: the layer
    refuses exactly those, while computing the distances in full for only some."""
    robot = load_robot(platform)
    scene = Scene.default(robot)
    brute = DistanceModel.from_scene(robot, scene)
    rng = np.random.default_rng(0)
    q = lift_path(robot, scene, (np.array(scene.surface.extent) / 2)[None], depth=0.001).q[0]
    walk = []
    for _ in range(600):
        q = np.clip(q + rng.normal(0.0, 0.001, robot.nq), robot.q_min, robot.q_max)
        walk.append(q)
    d = np.array([brute.distances(q).min() for q in walk])
    limit = float(np.quantile(d, 0.25))
    arm = connect(platform, robot=robot, scene=scene, safety=SafetyConfig(
        force_cap=robot.force_cap, workspace=(np.full(3, -10.0), np.full(3, 10.0)), collision_margin=limit))
    layer = arm.safety
    full = []
    dm = layer._distances
    compute = dm.distances
    dm.distances = lambda q: full.append(1) or compute(q)
    refused = []
    try:
        for q in walk:
            try:
                layer.check_static(q, 0.0)
                refused.append(False)
            except CollisionStop:
                refused.append(True)
                layer.reset()
    finally:
        arm.close()
    assert refused == (d < limit).tolist()
    assert len(full) < 0.8 * len(walk), len(full)       # the bound spared computations
