"""Executed simulation (Newton physics, OMPL planning, IK gate): filled in by later issues."""
