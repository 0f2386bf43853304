"""A REAL PX4 (SITL with SIH): its event texts fetched over MAVLink FTP, its EVENTs in words.

Finds PX4 through ``SHAPEFORM_PX4`` (default ``<repo>/../shared/sitl/px4``: ``bin/px4``,
``etc/``, ``links.txt``; see its README). ``px4_events_run.py`` boots one instance inside
private network and mount namespaces (``unshare -n``: loopback only, never the host network;
``private_tmp_prefix``: its own /tmp for PX4's /tmp/px4-sock-N, with the working directory,
the checkout, the PX4 folder and the interpreter kept at their paths, since a CI clone may
live under /tmp), sends ARM right away, fetches the metadata from the vehicle and prints one
RESULT line.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from shapeform.bridge.mavftp import mavlink_crc32

from tests.helpers import PYTHON, REPO, Child
from tests.sitl.netns import private_tmp_prefix

PX4 = Path(os.environ.get("SHAPEFORM_PX4", REPO.parent / "shared" / "sitl" / "px4"))
RUN = Path(__file__).with_name("px4_events_run.py")
EVENTS_XZ = PX4 / "etc" / "extras" / "all_events.json.xz"


NAMESPACES = ["unshare", "-n", "-m", "--propagation", "private"]
LOOPBACK_UP = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"]


def _netns_ok() -> bool:
    try:
        return (
            subprocess.run(
                [*NAMESPACES, "sh", "-c", "ip link set lo up"], capture_output=True, timeout=10
            ).returncode
            == 0
        )
    except (OSError, subprocess.TimeoutExpired):
        return False


pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not (PX4 / "bin" / "px4").is_file() or not (PX4 / "links.txt").is_file(),
        reason=f"needs PX4 SITL (SIH) at {PX4} (set SHAPEFORM_PX4)",
    ),
    pytest.mark.skipif(
        not _netns_ok(),
        reason="needs `unshare -n -m` (private network and "
        "mount namespaces) to run PX4 off the host",
    ),
]


def test_px4_event_texts_from_the_vehicle_and_boot_events_in_words(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    keep = [tmp_path, REPO, PX4, Path(sys.prefix), Path(sys.base_prefix)]
    cmd = [
        *LOOPBACK_UP,
        *private_tmp_prefix(tmp_path / "tmp", keep),
        PYTHON,
        str(RUN),
        "--px4",
        str(PX4),
        "--workdir",
        str(tmp_path),
        "--seconds",
        "40",
    ]
    child = spawn(cmd, timeout=70)
    result = json.loads(child.wait_for_line(r"^RESULT ", timeout=65).string[len("RESULT ") :])
    assert "error" not in result, result
    meta = result["metadata"]
    assert meta["error"] is None and meta["catalog_events"] > 300, meta
    general, events_file = meta["files"]
    assert general["uri"] == "mftp://etc/extras/component_general.json.xz"
    assert general["crc_over"] in ("file", "json") and events_file["crc_over"] == "file", meta
    served = EVENTS_XZ.read_bytes()  # the download is the vehicle's file, byte for byte
    assert (events_file["size"], events_file["crc_file"]) == (len(served), mavlink_crc32(served))

    texts = [e["text"] for e in result["events"]]
    assert "Arming denied: Resolve system health failures first" in texts, texts
    assert "No manual control input" in texts, texts
    assert any(t.startswith("logging: opening log file ") for t in texts), texts
    assert len(texts) >= 10 and result["arm_acks"][0] != "MAV_RESULT_ACCEPTED", result
    assert result["catalog_counts"]["unknown_id"] == result["catalog_counts"]["bad_arguments"] == 0

    # every EVENT & co. decoded with a good CRC: nothing bad, nothing of ours left unknown
    assert result["bad_frames"] == {}, result["bad_frames"]
    assert not {"395", "397", "410", "411", "412", "413"} & set(result["unknown_ids"])
    parsed = result["parsed"]
    assert parsed["EVENT"] == sum(result["event_receptions"].values()) >= len(texts)
    assert parsed["CURRENT_EVENT_SEQUENCE"] >= 1 and parsed["COMPONENT_METADATA"] >= 1
    assert parsed["COMPONENT_INFORMATION"] >= 1 and parsed["RESPONSE_EVENT_ERROR"] >= 1
    # PX4 took our REQUEST_EVENTs: an early event came again, the unavailable one was refused
    assert any(a["after"] >= 1 for q, a in result["asked"].items() if q != "40000"), result
    assert any(e["sequence"] == 40000 for e in result["event_errors"]), result
    assert result["receiver"]["lost"] == 0
