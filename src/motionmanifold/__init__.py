"""motionmanifold: controllable human motion synthesis on a GPLVM motion manifold.

Pipeline, one package per stage (data flows one way):
``mocap`` (skeletons, motions, file formats, kinematics) -> ``features`` (pose frames Y)
-> manifold -> dynamics -> control -> outputs.
"""

__version__ = "0.1.0"
