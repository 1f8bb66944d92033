"""``swarm bench``'s benchmarks: ``core`` (registry, rows, targets, main), ``planning``,
``runtime``, ``viewer``, ``campaigns`` and ``distributed``."""
