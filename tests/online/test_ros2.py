"""The ROS 2 node through the real middleware (rmw_fastrtps_cpp on loopback): the simulated
bag's messages published from a second node at 2x real time, with a NaN pose, a wrong-size
image and a relocalisation jump injected; what arrives is checked."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="the [ros2] extra is not installed (pip install 'intentnav[ros2]')")

from intentnav.data.bags.live import stream_bag  # noqa: E402
from intentnav.online.ros2 import BagPlayer  # noqa: E402

RATE = 2.0
# NaN poses between two camera frames, nine in a row; the node's odometry queue holds them all
# while it segments a frame (a depth-1 reader once lost all nine on a slow CI machine).
NAN_AT, NAN_FOR, BAD_IMAGE_AT, JUMP_AT, JUMP = 4.04, 0.42, 5.0, 6.0, 100.0


@pytest.fixture()
def ros_env(monkeypatch):
    env = {
        "ROS_LOCALHOST_ONLY": "1",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(100 + os.getpid() % 100),
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    }
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return {**os.environ, **env}


@pytest.mark.slow
def test_node_end_to_end(ros_env, checkpoint, sim_bag, tmp_path):
    import rclpy
    from nav_msgs.msg import Path
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from visualization_msgs.msg import Marker, MarkerArray

    log = open(tmp_path / "node.log", "w")  # noqa: SIM115 - closed after the node has stopped
    node_proc = subprocess.Popen(
        [sys.executable, "-m", "intentnav", "ros2", "--checkpoint", str(checkpoint), "--k", "5"],
        env=ros_env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    rclpy.init()
    try:
        node = rclpy.create_node("bag_player")
        player = BagPlayer(node)
        got = {"markers": [], "paths": [], "status": []}
        node.create_subscription(MarkerArray, "/intentnav/intentions", lambda m: got["markers"].append(m), 10)
        node.create_subscription(Path, "/intentnav/path", lambda m: got["paths"].append(m), 10)
        node.create_subscription(
            String, "/intentnav/status", lambda m: got["status"].append((time.perf_counter(), json.loads(m.data))), 50
        )
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        deadline = time.time() + 120
        while not player.subscribed():
            assert node_proc.poll() is None, (tmp_path / "node.log").read_text()
            assert time.time() < deadline, "the node never subscribed"
            ex.spin_once(timeout_sec=0.1)
        time.sleep(1.0)  # let every endpoint match

        sent_pose: dict[float, np.ndarray] = {}
        image_sent: dict[float, float] = {}
        messages = list(stream_bag(sim_bag))
        t0, wall0 = messages[0].log_time, time.perf_counter()
        injected, poses_sent = set(), 0
        for msg in messages:
            rel = msg.stamp - messages[0].stamp
            while (delay := wall0 + (msg.log_time - t0) / RATE - time.perf_counter()) > 0:
                ex.spin_once(timeout_sec=min(delay, 0.02))
            if msg.kind == "pose":
                p = msg.position + (np.array([JUMP, 0, 0]) if rel >= JUMP_AT else 0)
                if NAN_AT <= rel < NAN_AT + NAN_FOR:
                    p = np.array([np.nan, p[1], p[2]])
                player.publish(msg, position=p)
                poses_sent += 1
                if np.isfinite(p).all():
                    sent_pose[round(msg.stamp, 6)] = p[:2]
            elif msg.kind == "image" and rel >= BAD_IMAGE_AT and "image" not in injected:
                injected.add("image")  # this frame arrives raw and 10 x 10
                player.publish(dataclasses.replace(msg, data=bytes(300), format="raw:rgb8:10:10"))
            else:
                if msg.kind == "image":
                    image_sent[round(msg.stamp, 6)] = time.perf_counter()
                player.publish(msg)
        end = time.perf_counter() + 3.0
        while time.perf_counter() < end:
            ex.spin_once(timeout_sec=0.05)
        assert node_proc.poll() is None, "the node died:\n" + (tmp_path / "node.log").read_text()
    finally:
        rclpy.shutdown()
        node_proc.send_signal(signal.SIGINT)
        try:
            rc = node_proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            node_proc.kill()
            rc = None
        log.close()
    text = (tmp_path / "node.log").read_text()
    assert rc == 0, text
    start = messages[0].stamp
    ready = [s for _, s in got["status"] if s["ready"]]
    assert len(got["markers"]) == len(ready) >= 6 and len(got["paths"]) == len(ready)
    jump_t, after = start + JUMP_AT, 0
    for arr in got["markers"]:
        strips = [m for m in arr.markers if m.type == Marker.LINE_STRIP]
        assert arr.markers[0].action == Marker.DELETEALL and len(strips) == 5
        stamp = arr.markers[0].header.stamp.sec + arr.markers[0].header.stamp.nanosec * 1e-9
        assert all(m.header.frame_id == "map" for m in arr.markers)
        assert all(len(m.points) == 9 for m in strips)
        # Intentions start where the vehicle was at their stamp, as it was sent: never computed
        # across the relocalisation, and none before the history refilled after it.
        sent = sent_pose[round(stamp, 6)]
        np.testing.assert_allclose([strips[0].points[0].x, strips[0].points[0].y], sent, atol=1e-6)
        assert not (jump_t <= stamp < jump_t + 3.5 - 1e-6)
        after += stamp >= jump_t
    assert after, "no estimate after the relocalisation"
    last = got["status"][-1][1]["problems"]
    received = got["status"][-1][1]["received"]
    print("sent", poses_sent, "poses; received", received, "problems", last)
    # The last status is sent when the last frame is taken; only poses after it may be missing.
    assert received["add_pose"] >= poses_sent - 40
    assert last.get("pose_jump") == 1 and last.get("bad_pose", 0) >= 1 and last.get("bad_image", 0) >= 1
    assert any("history" in s["reason"] or "waiting" in s["reason"] for _, s in got["status"] if not s["ready"])
    assert "pose jumped" in text and "image dropped" in text  # one log line each, and the node went on
    # End-to-end latency, image published -> status of its intentions received.
    e2e = [wall - image_sent[round(s["image_stamp"], 6)] for wall, s in got["status"] if s["ready"]]
    assert all(0 < x < 30 for x in e2e) and all(s["latency_ms"] > 0 for s in ready)
    print(f"ROS 2 end to end: median {np.median(e2e) * 1e3:.1f} ms over {len(e2e)} estimates")
