"""Names written into every shapeform MCAP file, shared by the writer and the reader
(DESIGN.md §3, "MCAP").

Metadata records are string-to-string maps, so numbers are written as decimal strings
and structured values as JSON strings.
"""

from __future__ import annotations

__all__ = [
    "MESSAGE_ENCODING",
    "SCHEMA_ENCODING",
    "PROFILE",
    "SCENARIO_ATTACHMENT",
    "SCENARIO_MEDIA_TYPE",
    "META_SCENARIO",
    "META_GAPS",
    "META_RUN",
    "CHANNEL_META_DERIVED",
    "CHANNEL_META_UNCLASSIFIED",
]

#: Message encoding of every channel (MCAP well-known encoding).
MESSAGE_ENCODING = "json"
#: Schema encoding of every schema (MCAP well-known encoding).
SCHEMA_ENCODING = "jsonschema"
#: MCAP header profile: empty, the file uses no ROS profile.
PROFILE = ""

#: Attachment holding the scenario file, byte for byte.
SCENARIO_ATTACHMENT = "scenario.toml"
SCENARIO_MEDIA_TYPE = "application/toml"

#: Metadata {name, hash, attachment, attachment_sha256}, written when the run starts.
META_SCENARIO = "shapeform.scenario"
#: Metadata of per-sender sequence gaps (see `recording.gaps`), written at close.
META_GAPS = "shapeform.gaps"
#: Metadata of the run: wall-clock start/end, counts; written at close.
META_RUN = "shapeform.run"

#: Channel metadata key marking channels the recorder derived (not bus traffic, e.g.
#: the Foxglove views); `replay` must not publish them.
CHANNEL_META_DERIVED = "shapeform.derived"
#: Channel metadata key marking keys that `classify` did not know (recorded raw,
#: without a schema).
CHANNEL_META_UNCLASSIFIED = "shapeform.unclassified"
