"""GUI panels of the viewer: one tab each (Pose, Workspace, Release)."""
