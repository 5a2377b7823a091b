"""The object being tracked: scenes (MJCF + description), pose space, kinematics, shape parameters, cameras."""
