"""Recordings: the recorder, reading and salvage, analysis, re-fusion, checks, reports.

``from logs import load`` gives a recording's tables (pandas, read lazily): see
``logs.tables``. (Imported on first use: the recorder must not pay for pandas.)
"""


def __getattr__(name):
    if name == "load":
        from logs.tables import load

        return load
    raise AttributeError(f"module 'logs' has no attribute {name!r}")
