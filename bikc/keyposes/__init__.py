"""Bimanual keypose identification (paper Sec. IV-B): stage 1 per-arm heuristic keyposes, stage 2
coordination modes from contact graphs, stage 3 coordination-driven merging. The registered parts
(rules, identifiers, merge strategies) are imported by ``bikc.builtins``."""
