"""Grasp planning: inverse kinematics, trajectories and the pick-cycle state machine."""
