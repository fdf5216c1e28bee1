"""The evaluation stage: the MMD-based measures of the paper's Section 3, which label each window of
synthesized motion by the real trial it is closest to in distribution (the unbiased MMD^2 of Gretton
et al. 2012 with a Gaussian kernel whose bandwidth comes from the median heuristic), so stabilization
(Section 3.1) and transition (Section 3.2) can be scored without frame-by-frame ground truth."""
