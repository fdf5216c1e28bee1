"""Mocap data: skeletons, motions, file formats, kinematics."""
