"""Sub-commands of the distributed services and of the recordings (filled in as they land)."""


def add_commands(sub, add_mission, add_output, add_zenoh, add_run_id) -> None:
    return None
