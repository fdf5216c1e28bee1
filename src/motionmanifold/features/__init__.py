"""Pose features: the frame representation Y that the manifold embeds, and gait measures."""
