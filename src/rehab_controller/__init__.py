"""Reference trajectories, the RBF network, the three control laws and their nodes."""
