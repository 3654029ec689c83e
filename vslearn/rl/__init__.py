"""Reinforcement learning on CVA states: estimation, bins, Q-learning, modules, envs, policies."""
