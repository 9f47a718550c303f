"""Motion: the Gen3 model, inverse kinematics and time-optimal trajectories.

Plain, typed code over Pinocchio and toppra; nothing here imports py_trees.
"""
