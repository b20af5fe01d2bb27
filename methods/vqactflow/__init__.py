"""VQActFlow (paper Sec. IV): the policy (policy.py) and, later, its codebook critic (critic.py)."""
