"""Pieces every method shares: the DiT backbone, conditioning, flow path and Euler integrator."""
