"""``swarm view``: a live dashboard page and a Foxglove server for a run on the bus, or a
recording played back (``state``: what the page shows, built from bus messages; ``server``:
HTTP, WebSocket and the bus; ``foxglove_bridge``: the Foxglove WebSocket protocol)."""
