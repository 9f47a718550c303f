"""Perception: plain, typed functions from RGB-D frames to regions, grasps and handover targets.

Nothing in this package imports py_trees; the behaviours call into it.
"""
