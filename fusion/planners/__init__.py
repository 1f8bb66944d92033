"""Waypoint planners: every UAV's next heading under the same constraints.

Modules by role: ``base`` (what a planner is given and returns: ``PlanRequest``, ``Planner``),
``constraints`` (speed, turn and distance limits, the least-violation rule), ``objective``
(det of the Fisher information), ``joint`` (exhaustive joint choice), ``ascent``
(coordinate ascent, one UAV at a time or all at once), ``fim_planner`` (the paper's planner),
``baselines`` (straight, circle, random) and ``builtin`` (the registered plug-ins).
"""
