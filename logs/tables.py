"""Recordings as tables: ``from logs import load``; ``rec = load("run.mcap")``; ``rec.rss``...

Each table is a pandas DataFrame with typed columns, built from the run's ``History`` (the
same typed, run-checked decoding as every analysis) the first time it is asked for. The rows
are exactly the recording's messages of that kind; a recorded message that is not a valid
message of its key, or not the run's, is a row of ``problems`` instead (so the counts add up
to the file's). Times are UTC timestamps (nanoseconds).

| table | columns |
|---|---|
| ``rss`` | uav, step, seq, x, y, heading, rss_db, sender, t_wall, log_time, publish_time |
| ``estimates`` | step, seq, x, y, P_xx, P_xy, P_yy, claim_m, error_m, members, n_members, n_fused, fused, rejected, estimator, planner, mission_steps, t_wall, log_time, publish_time |
| ``waypoints`` | step, uav, seq, x, y, heading, fused_seq, t_wall, log_time, publish_time |
| ``ticks`` | step, uav, seq, fused_seq, commanded, t_wall, log_time, publish_time |
| ``events`` | step, seq, sender, kind, text, detail, t_wall, log_time |
| ``membership`` | role, id, joined, left (NaT while held) |
| ``truth`` | x, y, seed, sender, log_time |
| ``metadata`` | name, key, value |
| ``problems`` | kind, topic, sequence, log_time, reason |
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

TABLES = ("rss", "estimates", "waypoints", "ticks", "events", "controls", "membership", "truth",
          "metadata", "problems")


def _times(pd, ns):
    return pd.to_datetime(pd.Series(ns, dtype="int64"), unit="ns", utc=True)


def portable_times(df):
    """``df`` with its time columns in microseconds (UTC): the unit every common engine does
    arithmetic on as it reads it (DuckDB reads nanosecond ones as TIMESTAMPTZ_NS, on which
    neither ``max - min`` nor ``epoch_ms`` works; Spark has no nanosecond timestamps)."""
    times = [c for c in df.columns if str(df[c].dtype).startswith("datetime64[ns")]
    if not times:
        return df
    out = df.copy()
    for c in times:
        out[c] = out[c].dt.as_unit("us")
    return out


class RunTables:
    """The tables of one run (a recording, or the pieces of one)."""

    def __init__(self, paths):
        self.paths = [Path(p) for p in (paths if isinstance(paths, (list, tuple)) else [paths])]

    @cached_property
    def recording(self):
        from logs.reader import read_pieces

        return read_pieces(self.paths)

    @cached_property
    def history(self):
        from logs.analysis import history_of

        return history_of(self.recording)

    def _frame(self, rows: list[dict], columns: dict):
        """A DataFrame with exactly ``columns`` ({name: dtype}), also when empty."""
        import pandas as pd

        df = pd.DataFrame(rows, columns=list(columns))
        for name, dtype in columns.items():
            if dtype == "time":
                df[name] = _times(pd, df[name].astype("int64") if len(df) else [])
            elif dtype is not None:
                df[name] = df[name].astype(dtype)
        return df

    @cached_property
    def rss(self):
        rows = [{"uav": e.msg.uav_id, "step": e.msg.step, "seq": e.msg.seq,
                 "x": e.msg.position[0], "y": e.msg.position[1], "heading": e.msg.heading,
                 "rss_db": e.msg.rss_db, "sender": e.msg.sender,
                 "t_wall": int(e.msg.t_wall * 1e9), "log_time": e.log_time,
                 "publish_time": e.publish_time}
                for e in self.history.of_kind("rss")]
        return self._frame(rows, {"uav": "int32", "step": "int32", "seq": "int64",
                                  "x": "float64", "y": "float64", "heading": "float64",
                                  "rss_db": "float64", "sender": "string", "t_wall": "time",
                                  "log_time": "time", "publish_time": "time"})

    @cached_property
    def estimates(self):
        import math

        truth = self.history.truth()
        rows = []
        for e in self.history.estimates():
            m = e.msg
            rows.append({
                "step": m.step, "seq": m.seq, "x": m.estimate[0], "y": m.estimate[1],
                "P_xx": m.P[0][0], "P_xy": m.P[0][1], "P_yy": m.P[1][1],
                "claim_m": math.sqrt(max(m.P[0][0] + m.P[1][1], 0.0)),
                "error_m": (math.dist(m.estimate, truth.source) if truth is not None
                            else math.nan),
                "members": list(m.members), "n_members": len(m.members),
                "n_fused": len(m.fused), "fused": [[f.uav_id, f.seq] for f in m.fused],
                "rejected": json.dumps(m.rejected, sort_keys=True),
                "estimator": m.estimator, "planner": m.planner,
                "mission_steps": m.mission_steps, "t_wall": int(m.t_wall * 1e9),
                "log_time": e.log_time, "publish_time": e.publish_time})
        return self._frame(rows, {
            "step": "int32", "seq": "int64", "x": "float64", "y": "float64",
            "P_xx": "float64", "P_xy": "float64", "P_yy": "float64", "claim_m": "float64",
            "error_m": "float64", "members": None, "n_members": "int32", "n_fused": "int32",
            "fused": None, "rejected": "string", "estimator": "string", "planner": "string",
            "mission_steps": "int32", "t_wall": "time", "log_time": "time",
            "publish_time": "time"})

    @cached_property
    def waypoints(self):
        rows = [{"step": e.msg.step, "uav": e.msg.uav_id, "seq": e.msg.seq,
                 "x": e.msg.waypoint[0], "y": e.msg.waypoint[1], "heading": e.msg.heading,
                 "fused_seq": e.msg.fused_seq, "t_wall": int(e.msg.t_wall * 1e9),
                 "log_time": e.log_time, "publish_time": e.publish_time}
                for e in self.history.of_kind("waypoint")]
        return self._frame(rows, {"step": "int32", "uav": "int32", "seq": "int64",
                                  "x": "float64", "y": "float64", "heading": "float64",
                                  "fused_seq": "int64", "t_wall": "time", "log_time": "time",
                                  "publish_time": "time"})

    @cached_property
    def ticks(self):
        """The fusion's word to a member that a step closed, when no waypoint said it."""
        rows = [{"step": e.msg.step, "uav": e.msg.uav_id, "seq": e.msg.seq,
                 "fused_seq": e.msg.fused_seq, "commanded": e.msg.commanded,
                 "t_wall": int(e.msg.t_wall * 1e9), "log_time": e.log_time,
                 "publish_time": e.publish_time} for e in self.history.of_kind("tick")]
        return self._frame(rows, {"step": "int32", "uav": "int32", "seq": "int64",
                                  "fused_seq": "int64", "commanded": "bool", "t_wall": "time",
                                  "log_time": "time", "publish_time": "time"})

    @cached_property
    def events(self):
        rows = [{"step": e.msg.step, "seq": e.msg.seq, "sender": e.msg.sender,
                 "kind": e.msg.kind, "text": e.msg.text,
                 "detail": json.dumps(e.msg.detail, sort_keys=True),
                 "t_wall": int(e.msg.t_wall * 1e9), "log_time": e.log_time}
                for e in self.history.of_kind("event")]
        return self._frame(rows, {"step": "int32", "seq": "int64", "sender": "string",
                                  "kind": "string", "text": "string", "detail": "string",
                                  "t_wall": "time", "log_time": "time"})

    @cached_property
    def controls(self):
        """The fault scheduler's handshake with the fusion (barrier, resume, backfill)."""
        rows = [{"step": e.msg.step, "seq": e.msg.seq, "sender": e.msg.sender,
                 "action": e.msg.action, "at_step": e.msg.at_step,
                 "members": json.dumps(e.msg.members), "excused": json.dumps(e.msg.excused),
                 "t_wall": int(e.msg.t_wall * 1e9), "log_time": e.log_time}
                for e in self.history.of_kind("control")]
        return self._frame(rows, {"step": "int32", "seq": "int64", "sender": "string",
                                  "action": "string", "at_step": "int32", "members": "string",
                                  "excused": "string", "t_wall": "time", "log_time": "time"})

    @cached_property
    def membership(self):
        """One row per time a process held its liveliness token."""
        import pandas as pd

        rows, up = [], {}
        for e in self.history.of_kind("alive"):
            role, _, ident = e.topic.split("/alive/", 1)[1].partition("/")
            key = (role, ident)
            if e.msg.alive:
                up.setdefault(key, e.log_time)
            elif key in up:
                rows.append({"role": role, "id": ident, "joined": up.pop(key),
                             "left": e.log_time})
        rows += [{"role": r, "id": i, "joined": t, "left": None} for (r, i), t in up.items()]
        rows.sort(key=lambda r: r["joined"])
        df = pd.DataFrame(rows, columns=["role", "id", "joined", "left"])
        df["role"] = df["role"].astype("string")
        df["id"] = df["id"].astype("string")
        df["joined"] = pd.to_datetime(df["joined"].astype("Int64"), unit="ns", utc=True)
        df["left"] = pd.to_datetime(df["left"].astype("Int64"), unit="ns", utc=True)
        return df

    @cached_property
    def truth(self):
        rows = [{"x": e.msg.source[0], "y": e.msg.source[1], "seed": e.msg.seed,
                 "sender": e.msg.sender, "log_time": e.log_time}
                for e in self.history.of_kind("truth")]
        return self._frame(rows, {"x": "float64", "y": "float64", "seed": "int64",
                                  "sender": "string", "log_time": "time"})

    @cached_property
    def metadata(self):
        rows = [{"name": n, "key": k, "value": v}
                for n, d in self.recording.metadata.items() for k, v in d.items()]
        return self._frame(rows, {"name": "string", "key": "string", "value": "string"})

    @cached_property
    def problems(self):
        rows = [{"kind": p.kind, "topic": p.topic, "sequence": p.sequence,
                 "log_time": p.log_time, "reason": p.reason} for p in self.history.problems]
        return self._frame(rows, {"kind": "string", "topic": "string", "sequence": "int64",
                                  "log_time": "time", "reason": "string"})

    def export(self, out: Path, fmt: str = "parquet", overwrite: bool = False) -> list[Path]:
        """Every table to ``out/<table>.<fmt>``; written whole or not at all, and never over
        an existing file unless ``overwrite``."""
        from swarm.kernel.errors import UsageError
        from swarm.kernel.files import temporary_beside

        out.mkdir(parents=True, exist_ok=True)
        targets = {t: out / f"{t}.{fmt}" for t in TABLES}
        existing = [p for p in targets.values() if p.exists()]
        if existing and not overwrite:
            raise UsageError(f"{existing[0]} exists: refusing to overwrite it (--overwrite "
                             "replaces it)")
        written = []
        for name, path in targets.items():
            df = getattr(self, name)
            tmp = temporary_beside(path)
            try:
                if fmt == "parquet":
                    portable_times(df).to_parquet(tmp, engine="pyarrow", index=False)
                else:
                    flat = df.copy()
                    for col in ("members", "fused"):
                        if col in flat:
                            flat[col] = flat[col].map(json.dumps)
                    flat.to_csv(tmp, index=False)
                tmp.replace(path)
            finally:
                tmp.unlink(missing_ok=True)
            written.append(path)
        return written


def load(*paths) -> RunTables:
    """The tables of a recording (or of the pieces of one run), read when first used."""
    if len(paths) == 1 and isinstance(paths[0], (list, tuple)):
        paths = tuple(paths[0])
    if not paths:
        raise TypeError("load() needs a recording")
    return RunTables(list(paths))
