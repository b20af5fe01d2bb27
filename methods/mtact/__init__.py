"""MT-ACT (RoboAgent): a CVAE transformer over action chunks with language as FiLM and a token (policy.py)."""
