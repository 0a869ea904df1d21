"""Robot models, organ surface and scene, IK, path lifting and timing."""
