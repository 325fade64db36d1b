"""Simulated 2-DOF rehabilitation robot: dynamics (10), user force and the plant node."""
