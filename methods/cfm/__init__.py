"""CFM: continuous flow matching on raw action chunks with the shared DiT (the policy is in policy.py)."""
