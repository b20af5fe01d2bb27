"""VQ-BeT: its own residual VQ over action chunks + a GPT with code and offset heads (policy.py)."""
