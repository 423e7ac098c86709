"""Open-loop optimal data: BVP solvers, acceptance checks, generation and the dataset cache."""
