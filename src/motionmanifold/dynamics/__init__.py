"""The dynamics network DYN(X_t, X_t^c) (paper Section 2.2), its training data and training."""
