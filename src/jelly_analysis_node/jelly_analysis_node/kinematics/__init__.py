"""Kinematics of tracked animals: the model parameters a recording identifies."""
