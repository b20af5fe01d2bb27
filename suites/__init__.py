"""Suites: tasks, gymnasium envs, scripted-expert demos, fixed initial states, outcomes."""
