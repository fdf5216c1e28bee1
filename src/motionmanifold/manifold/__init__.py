"""The latent motion manifold (paper Section 2.1): a MAP GPLVM, exact or sparse, and its decoder."""
