"""Tracking: error measures, the objective and its budget clock, the frame loop and its hooks, the tracker,
initialisation, loss recovery, frame differences, metrics, and the run description and its build."""
