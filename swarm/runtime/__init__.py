"""Running a mission as processes: the launcher (spawning children that die with it), the
supervisor (restarting a dead fusion or recorder), the launcher's view of the bus, the router
service and ``--secure``'s certificates and access control."""
