"""Cycle analysis: signal conditioning, linear characterisation, nonlinear models and their fits."""
