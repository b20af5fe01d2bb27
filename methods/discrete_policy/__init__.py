"""Discrete Policy (Wu et al., ICRA 2025) as re-implemented by the VQActFlow paper: the policy (policy.py)."""
