"""A sweep's files: ``sweep.json`` (which sweep this folder holds) and the part files.

Each finished chunk is written at once to ``parts/chunk-FIRSTID.parquet``
(to a temporary name, then renamed, so a part is whole or absent); a rerun
reads them back and runs only the missing run ids.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
import warnings
from pathlib import Path

#: Version of the layout of ``sweep.json`` (part of a sweep's identity).
_FORMAT = 1

#: Column order of the table: these first, then the sampled inputs, the outcomes ...
_FIRST = ["run_id", "sim_seed"]
_OUTCOMES = [
    "converged",
    "status",
    "reason",
    "t_end_s",
    "settling_time_s",
    "max_position_error_m",
    "final_position_error_m",
    "max_attitude_error_deg",
    "final_attitude_error_deg",
    "max_force_normal_N",
    "final_force_normal_N",
    "time_saturated_s",
]


def _ordered(df, inputs: list[str]):
    per_rotor = sorted(
        (c for c in df.columns if c.startswith("time_saturated_s_")),
        key=lambda c: int(c.rsplit("_", 1)[1]),
    )
    head = _FIRST + inputs + _OUTCOMES + per_rotor
    head += ["energy_balance_residual_J", "wall_time_s", "worker"]
    cols = [c for c in head if c in df.columns]
    return df[cols + [c for c in df.columns if c not in cols]]


def _atomic_parquet(df, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def fingerprint(identity: dict) -> str:
    """SHA-256 of a sweep's identity (``sweep.json`` without ``info``): every part
    file carries it, so a part copied in from another sweep is recognised."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()


def _content_sha(df) -> str:
    """SHA-256 of a table's values and column names (not of the file's bytes,
    which the parquet writer may lay out differently)."""
    import pandas as pd

    h = hashlib.sha256("\x1f".join(map(str, df.columns)).encode())
    h.update(pd.util.hash_pandas_object(df, index=False).to_numpy().tobytes())
    return h.hexdigest()


def _write_part(parts: Path, rows: list[dict], inputs: list[str], sweep: str = "") -> None:
    """One chunk's rows as ``chunk-FIRST.parquet``, with the sweep's fingerprint and
    the rows' checksum in the file's metadata (checked by :func:`_read_parts`)."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    df = _ordered(pd.DataFrame(rows), inputs)
    first = int(df["run_id"].min())
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = {**(table.schema.metadata or {}), b"phuav_sweep": sweep.encode(),
            b"phuav_sha256": _content_sha(df).encode()}  # fmt: skip
    path = parts / f"chunk-{first:05d}.parquet"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        pq.write_table(table.replace_schema_metadata(meta), tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _read_parts(parts: Path, n: int, sweep: str = ""):
    """The rows already done (deduplicated by run id), or None.  A part that
    cannot be read, that belongs to another sweep (``sweep``: its fingerprint)
    or whose rows do not match their checksum is left out with a warning: its
    runs are simply run again."""
    import pandas as pd
    import pyarrow.parquet as pq

    frames = []
    for p in sorted(parts.glob("chunk-*.parquet")):
        try:
            table = pq.read_table(p)
            df = table.to_pandas()
        except (OSError, ValueError) as e:  # unreadable: its runs are simply run again
            warnings.warn(f"ignoring unreadable part {p}: {e}", stacklevel=3)
            continue
        meta = table.schema.metadata or {}
        # a part written before parts carried a fingerprint: sweep.json vouches for it
        tag = meta.get(b"phuav_sweep")
        if sweep and tag is not None and tag.decode() != sweep:
            warnings.warn(f"ignoring part {p}: it belongs to another sweep; its runs run again",
                          stacklevel=3)  # fmt: skip
            continue
        want = meta.get(b"phuav_sha256", b"").decode()
        if want and _content_sha(df) != want:
            warnings.warn(f"ignoring part {p}: its rows do not match their checksum (corrupted); "
                          "its runs run again", stacklevel=3)  # fmt: skip
            continue
        frames.append(df)
    if not frames:
        return None
    df = pd.concat(frames, ignore_index=True)
    df = df[(df["run_id"] >= 0) & (df["run_id"] < n)]
    return df.drop_duplicates("run_id", keep="last").sort_values("run_id", ignore_index=True)


def _prepare_dir(out: Path, identity: dict) -> None:
    """Make ``out``; record the sweep in ``sweep.json``, or check that it is the same one."""
    from phuav import __version__

    out.mkdir(parents=True, exist_ok=True)
    meta = out / "sweep.json"
    parts = out / "parts"
    has_parts = parts.exists() and any(parts.glob("chunk-*.parquet"))
    if meta.exists() and has_parts:
        try:
            old = json.loads(meta.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(
                f"{meta} is not valid JSON ({e}); choose a new --out or delete {out}"
            ) from None
        old_id = {k: v for k, v in old.items() if k != "info"}
        if old_id != identity:
            diff = sorted(
                k for k in set(old_id) | set(identity) if old_id.get(k) != identity.get(k)
            )
            k = diff[0]
            raise ValueError(
                f"{out} holds a different sweep ({', '.join(diff)} differ; e.g. {k}: "
                f"{_short(old_id.get(k))} there, {_short(identity.get(k))} now); "
                f"choose a new --out (or delete {out} to start over)"
            )
    elif has_parts:
        raise ValueError(
            f"{out}/parts holds results but no sweep.json says which sweep they belong to; "
            "choose a new --out"
        )
    else:  # new, or a sweep that stopped before any run was saved: nothing to lose
        info = {"phuav_version": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        tmp = meta.with_name(f".sweep.json.{uuid.uuid4().hex[:8]}.tmp")
        tmp.write_text(json.dumps({**identity, "info": info}, indent=2) + "\n")
        os.replace(tmp, meta)
    parts.mkdir(exist_ok=True)


def _short(v) -> str:
    s = json.dumps(v)
    return s if len(s) <= 60 else s[:57] + "..."
