"""Decode the Foxglove views (protobuf on the Foxglove SDK's schemas) with the schema a file
or a server gives, through Google's protobuf runtime: what Foxglove and Lichtblick do, and
independent of the SDK that encoded them."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

__all__ = ["proto_decoder", "read_views"]


def proto_decoder(schema_name: str, descriptor_set: bytes) -> Callable[[bytes], Any]:
    """``data -> message`` for ``schema_name`` described by a FileDescriptorSet."""
    files = list(descriptor_pb2.FileDescriptorSet.FromString(descriptor_set).file)
    pool = descriptor_pool.DescriptorPool()
    added: set[str] = set()
    while files:  # dependencies first, whatever the order in the set
        ready = [f for f in files if set(f.dependency) <= added]
        if not ready:
            raise ValueError(f"{schema_name}: unresolvable dependencies in the descriptor set")
        for f in ready:
            pool.Add(f)
            added.add(f.name)
            files.remove(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))

    def decode(data: bytes) -> Any:
        msg = cls()
        msg.ParseFromString(data)
        return msg

    return decode


def read_views(path: Path) -> dict[str, list[Any]]:
    """Every message of the file's protobuf channels, decoded by the ``mcap`` reader with
    ``mcap-protobuf-support`` (the schema stored in the file), by topic."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out: dict[str, list[Any]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channels = summary.channels.values() if summary is not None else ()
        topics = [c.topic for c in channels if c.message_encoding == "protobuf"]
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(topics=topics):
            out.setdefault(channel.topic, []).append(decoded)
    return out
