"""bridge: the MAVLink side of shapeform (DESIGN.md §2 "bridge", §3 "MAVLink").

Streams each agent's velocity command to its autopilot as SET_POSITION_TARGET_LOCAL_NED,
sends heartbeats, reads telemetry back into the common formation frame, and records a
``.tlog``. The core (``bridge.core.BridgeCore``) has an injected clock and no bus imports;
``bridge.runner`` moves its bytes over pymavlink links; ``bridge.process`` is the
``shapeform bridge`` process and ``bridge.bus`` (with ``bridge.outbox``) its Zenoh side.

pymavlink 2.4.50 frames MAVLink 1 unless ``MAVLINK20`` is in the environment before
``pymavlink.mavutil`` is imported (or before it selects a dialect), so the package sets
it here, before any of its modules imports pymavlink. ``bridge.packets`` also encodes
with the v2.0 ``common`` dialect module directly, so the framing does not depend on it.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

__all__: list[str] = []
