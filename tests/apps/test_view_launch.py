"""``vision-rc launch --view PORT``: a Foxglove client watches the cell while it runs.

The client is the protocol-speaking one of ``test_view.py``: it subscribes to the cell's
channels as advertised and decodes what the running cell publishes (the rc's errors, the
robot's joint states, the TF tree) with the advertised schemas only.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from contextlib import ExitStack

import pytest
from test_view import ROOT, Viewer, free_port, message_class

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TOPICS = ("/tracker/error", "/robot/joint_states", "/tf")
#: the cell's start-up (imports, the cell check, liveliness) and its run, bounded
LAUNCH_TIMEOUT_S = 600.0


def test_a_viewer_decodes_the_running_cell_through_launch_view(tmp_path) -> None:
    port, entry = free_port(), free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "vision_rc.apps.cli", "launch", "tests/data/record.toml",
         "--out", str(tmp_path / "run"), "--entry", f"tcp/127.0.0.1:{entry}",
         "--cycles", "2", "--view", str(port)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got: dict[str, list[bytes]] = {topic: [] for topic in TOPICS}
    try:
        assert proc.stdout is not None
        url = None
        deadline = time.monotonic() + LAUNCH_TIMEOUT_S
        lines = []
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            match = re.search(r"live view on (ws://\S+)", line)
            url = match.group(1) if match else None
        assert url == f"ws://127.0.0.1:{port}", "".join(lines)
        with ExitStack() as stack:
            viewer = Viewer(url, stack)
            viewer.wait_advertised(TOPICS)
            viewer.subscribe(TOPICS)
            while not all(got.values()) and time.monotonic() < deadline:
                topic, _, payload = viewer.next_message()
                got[topic].append(payload)
            classes = {topic: message_class(viewer.channels[topic]) for topic in TOPICS}
        assert proc.wait(timeout=LAUNCH_TIMEOUT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
    assert all(got.values()), {topic: len(v) for topic, v in got.items()}
    error = classes["/tracker/error"].FromString(got["/tracker/error"][0])
    assert error.via_index < 12 and error.quality >= 0
    joints = classes["/robot/joint_states"].FromString(got["/robot/joint_states"][0])
    assert len(joints.joints) == 6
    tf = classes["/tf"].FromString(got["/tf"][0])
    children = {t.child_frame_id for t in tf.transforms}
    assert {"camera", "base", "flange", "marker"} <= children
