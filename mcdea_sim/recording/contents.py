"""One streaming pass over an MCAP file: definitions, metadata, counts, damage.

Shared by the reader (:mod:`.reader`), the recovery (:mod:`.recover`) and
the Rerun converter (:mod:`mcdea_sim.viz.convert`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .bag import RecordingError
from .mcap_scan import (
    Attachment,
    Channel,
    Chunk,
    Damage,
    End,
    Header,
    Metadata,
    Schema,
    walk,
)


@dataclasses.dataclass
class Contents:
    """One pass over a file: definitions, metadata, counts, damage."""
    header: Header | None = None
    schemas: dict = dataclasses.field(default_factory=dict)
    channels: dict = dataclasses.field(default_factory=dict)
    metadata: list = dataclasses.field(default_factory=list)
    attachments: list = dataclasses.field(default_factory=list)
    counts: dict = dataclasses.field(default_factory=dict)          # channel id -> messages
    first: dict = dataclasses.field(default_factory=dict)           # channel id -> first log ns
    last: dict = dataclasses.field(default_factory=dict)            # channel id -> last log ns
    unordered: set = dataclasses.field(default_factory=set)         # channel ids out of order
    damage: list = dataclasses.field(default_factory=list)
    end: End | None = None

    @property
    def damage_text(self) -> str:
        if not self.damage:
            return ""
        skipped = sum(d.length for d in self.damage)
        return f"{len(self.damage)} damaged region(s), {skipped} bytes, first {self.damage[0].reason}"


def contents(mcap_path: Path, on_chunk=None) -> Contents:
    """Walk ``mcap_path`` once; ``on_chunk(contents, chunk)`` sees every chunk."""
    out = Contents()
    try:
        for event in walk(mcap_path):
            if isinstance(event, Chunk):
                _count(out, event)
                if on_chunk is not None:
                    on_chunk(out, event)
            elif isinstance(event, Schema):
                out.schemas.setdefault(event.id, event)
            elif isinstance(event, Channel):
                out.channels.setdefault(event.id, event)
            elif isinstance(event, Metadata):
                out.metadata.append(event)
            elif isinstance(event, Damage):
                out.damage.append(event)
            elif isinstance(event, Attachment):
                out.attachments.append(event)
            elif isinstance(event, Header):
                out.header = out.header or event
            elif isinstance(event, End):
                out.end = event
    except OSError as exc:
        raise RecordingError(f"{mcap_path}: cannot read: {exc}") from exc
    return out


def _count(out: Contents, chunk: Chunk) -> None:
    if not len(chunk):
        return
    ids, counts = np.unique(chunk.channel, return_counts=True)
    for cid, n in zip(ids.tolist(), counts.tolist()):
        times = chunk.log_time[chunk.channel == cid]
        out.counts[cid] = out.counts.get(cid, 0) + n
        if cid in out.last and times[0] < out.last[cid] or np.any(np.diff(times) < 0):
            out.unordered.add(cid)
        out.first.setdefault(cid, int(times[0]))
        out.last[cid] = int(times[-1])
