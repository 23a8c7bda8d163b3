import cv2
import numpy as np

from intentnav.cli import main
from intentnav.online.build import build_stream
from intentnav.replay import replay


def test_replay_scores_against_the_bag_and_writes_a_readable_video(tmp_path, checkpoint, sim_bag):
    video = tmp_path / "out.mp4"
    out = replay(
        sim_bag, lambda threaded: build_stream(checkpoint, k=5, threaded=threaded), video, rate=0.0, status=False
    )
    # 12 s of bag, frames every 0.5 s, 3.5 s of history needed: the frames from 3.5 s on.
    assert 15 <= out["estimates"] <= 18, out
    assert out["scored"] == out["estimates"] - 8  # the last 4 s have no future in the bag
    assert 0 < out["min_ade_m"] <= out["random_ade_m"] < 5
    assert out["latency_median_ms"] > 0 and out["not_ready"]
    cap = cv2.VideoCapture(str(video))
    frames = []
    ok, frame = cap.read()
    while ok:
        frames.append(frame)
        ok, frame = cap.read()
    assert len(frames) == out["video_frames"] == out["estimates"]
    assert frames[0].shape == (96, 128, 3)  # twice the 64 x 48 camera
    assert np.abs(np.diff(np.stack(frames).astype(int), axis=0)).mean() > 1  # it moves


def test_replay_command_and_its_errors(tmp_path, checkpoint, sim_bag, capsys):
    summary = tmp_path / "s.json"
    args = ["replay", str(sim_bag), "--checkpoint", str(checkpoint), "--rate", "0", "--k", "4"]
    assert main([*args, "--json", str(summary)]) == 0
    assert "estimates in 12 s of bag" in capsys.readouterr().out and summary.is_file()
    assert main(["replay", str(tmp_path / "nope.bag"), "--checkpoint", str(checkpoint)]) == 2
    assert "no such bag" in capsys.readouterr().err
    assert main([*args, "--mount", "1", "2", "3"]) == 2
    assert "6 numbers (x y z roll pitch yaw) or 16" in capsys.readouterr().err
    assert main([*args, "--video", str(tmp_path / "v.avi")]) == 2
    assert "name it .mp4" in capsys.readouterr().err
