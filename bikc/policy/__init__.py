"""Deployment: the hierarchical controller of the paper's Algorithm 1 and the flat baselines.

Policies follow the runner's protocol (``bikc.envs.runner``): ``reset(n)`` and ``act(obs) -> (B, 14)``
once per control step, batched over environments with separate state for each.
"""

from bikc.policy.flat import ChunkPolicy, TemporalEnsemblePolicy
from bikc.policy.hierarchical import HierarchicalPolicy, keypose_reached
from bikc.policy.load import build_policy, load_module

__all__ = ["ChunkPolicy", "HierarchicalPolicy", "TemporalEnsemblePolicy", "build_policy", "keypose_reached", "load_module"]
