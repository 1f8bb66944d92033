"""The mission in one process: UAV kinematics + simulated sensors + the fusion engine, the
same code the distributed services run (``mission``: one run; ``batch``: many runs advanced
together; ``montecarlo``: runs on every core)."""
