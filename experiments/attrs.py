"""What the experiments store that the reports read, apart from the experiments (and torch), so that a report
need not load them: the user attributes that mark their studies, and E1's robot conditions."""

ELBO_DIVERSITY_ATTR = "elbo_diversity"
"""the study user attribute that marks an E1 study (experiments.elbo_diversity) and holds its settings"""
ELBO_REGIME_ATTR = "elbo_regime"
"""the study user attribute that marks a regime study (experiments.elbo_regime): {"profile": ...}"""

ROBOT_VARIABLES: dict[str, tuple[float, ...]] = {
    # Degrees, top-down to grazing, orbiting the default camera's lookat (the workspace's middle): from
    # above it sees the whole arm move, tilted down to the horizon less of it (pixel std over 300 goal
    # images 55.7, 41.8, 26.6, 12.2 at seed 0).
    "camera_elevation": (-90.0, -70.0, -45.0, -20.0),
    # Pixel std 14.3, 19.4, 26.6; beyond 1.0 the hand's goals leave the default camera's view (26.9 at 1.5).
    "workspace_scale": (0.25, 0.5, 1.0),
}
"""RobotEnv("reach", ...) parameters of the robot half and their values"""
