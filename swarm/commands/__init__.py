"""The commands: one module per command or command group, each with ``add_parsers(sub)``.

``swarm.cli`` assembles them into the ``swarm`` command line. Command modules import their
heavy dependencies inside the functions that run a command, so that building the parser stays
cheap (``swarm uav`` starts many times at once and must load zenoh + numpy only).
"""
