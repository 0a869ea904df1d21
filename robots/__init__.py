"""Robot models, organ surface and scene, IK, path lifting and timing.

    from robots import load_robot, Scene, lift_path
    robot = load_robot("ur5")                 # also "dvrk_psm", "irep"
    scene = Scene.default(robot)
    traj = lift_path(robot, scene, path_uv, depth=0.003)
"""
from .errors import (CollisionError, JointLimitError, ModelError, PathError, RobotError,
                     UnreachableError)
from .lift import JointTrajectory, lift_path, lift_retract
from .load import KNOWN_ROBOTS, load_robot
from .reachability import Reachability, probe_reachability
from .robot import Robot
from .scene import Obstacle, Scene
from .surface import DomeSurface, FlatSurface, Surface

__all__ = ["CollisionError", "DomeSurface", "FlatSurface", "JointLimitError", "JointTrajectory",
           "KNOWN_ROBOTS", "ModelError", "Obstacle", "PathError", "Reachability", "Robot", "RobotError",
           "Scene", "Surface", "UnreachableError", "lift_path", "lift_retract", "load_robot", "probe_reachability"]
