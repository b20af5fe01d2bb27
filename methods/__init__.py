"""Policies: one folder per method, each behind the registry in harness/protocol/registry.py."""
