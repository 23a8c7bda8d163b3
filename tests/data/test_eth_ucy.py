import numpy as np
import pytest

from intentnav.data.eth_ucy import SCENES, EthUcy, read_sgan_file, sgan_windows
from intentnav.errors import DataError

# SOURCE.md section 3: windows / pedestrian trajectories per test split.
EXPECTED_TEST = {
    "eth": (70, 181),
    "hotel": (301, 1053),
    "univ": (947, 24334),
    "zara1": (602, 2253),
    "zara2": (921, 5833),
}


@pytest.mark.parametrize("scene", SCENES)
def test_sgan_window_counts_on_real_files(eth_ucy_root, scene):
    test = EthUcy(eth_ucy_root, scene).load("test")
    assert (test.num_groups, len(test)) == EXPECTED_TEST[scene]
    assert test.past.shape[1:] == (8, 2) and test.future.shape[1:] == (12, 2)


def test_train_val_counts_on_real_files(eth_ucy_root):
    a = EthUcy(eth_ucy_root, "eth")
    assert (a.load("train").num_groups, len(a.load("train"))) == (2785, 29809)
    assert (a.load("val").num_groups, len(a.load("val"))) == (660, 5349)


def test_windows_know_their_present_and_the_place_tracks_their_scene(eth_ucy_root):
    a = EthUcy(eth_ucy_root, "zara1")
    test = a.load("test")
    rows = read_sgan_file(a.files("test")[0])
    # the present time is the frame of the last observed position: find that row
    i = 0
    hit = (np.abs(rows[:, 0] * 0.04 - test.extras["time"][i]) < 1e-9) & (
        np.abs(rows[:, 2:] - test.past[i, -1]) < 1e-3
    ).all(1)
    assert hit.any() and (test.extras["file"] == 0).all()
    (timed,) = a.timed_positions("test")
    assert timed.shape == (len(rows), 3)
    tracks = a.place_tracks()  # crowds_zara02 and 03, train and val parts
    assert len(tracks) > 100 and all(t.shape[1] == 2 for t in tracks)
    assert EthUcy(eth_ucy_root, "eth").place_tracks() == []


def _write(tmp_path, text, name="f.txt"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_windowing_rules_by_hand(tmp_path):
    # 4 unique frames, windows of 2+1: starts 0 and 1. Ped 1 in all frames, ped 2 in 0-2,
    # ped 3 only in frame 30 -> window 0 has peds 1,2; window 1 has peds 1,2 (frames 10-30).
    rows = []
    for f in (0, 10, 20, 30):
        rows.append(f"{f}\t1\t{f / 10}\t0.123456")
        if f <= 20:
            rows.append(f"{f}\t2\t0\t{f / 10}")
        if f == 30:
            rows.append(f"{f}\t3\t5\t5")
    data = read_sgan_file(_write(tmp_path, "\n".join(rows)))
    traj, window, _ = sgan_windows(data, obs_len=2, pred_len=1)
    assert window.tolist() == [0, 0]  # window 1 has only ped 1 (ped 2 lacks frame 30)
    np.testing.assert_allclose(traj[0, :, 0], [0.0, 1.0, 2.0])
    assert traj[0, 0, 1] == 0.1235  # rounded to 4 decimals, as sgan
    traj, window, _ = sgan_windows(data, obs_len=2, pred_len=1, min_agents=1)
    assert window.tolist() == [0, 0, 1]


def test_gaps_between_frames_are_ignored_like_sgan(tmp_path):
    rows = [f"{f}\t{p}\t{f}\t{p}" for f in (0, 10, 500, 510) for p in (1, 2)]
    traj, window, _ = sgan_windows(read_sgan_file(_write(tmp_path, "\n".join(rows))), 2, 2)
    assert traj.shape == (2, 4, 2) and window.tolist() == [0, 0]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0\t1\t1.0\n", r"f.txt:1: expected 4 numbers"),
        ("0\t1\t1.0\t2\n10\t1\tx\t2\n", r"f.txt:2: not a number"),
        ("0\t1\t1.0\tnan\n", r"f.txt:1: non-finite"),
        ("10\t1\t1\t2\n0\t1\t1\t2\n", r"f.txt:2: frame 0 comes after a later frame"),
        ("0\t1\t1\t2\n0\t1\t1\t3\n", r"f.txt:2: pedestrian 1 appears twice in frame 0"),
    ],
)
def test_malformed_files_name_file_and_line(tmp_path, text, message):
    with pytest.raises(DataError, match=message):
        read_sgan_file(_write(tmp_path, text))


def test_missing_folder_and_empty_split(tmp_path):
    with pytest.raises(DataError, match="no such folder"):
        EthUcy(tmp_path, "eth")
    for split in ("train", "val", "test"):
        (tmp_path / "eth" / split).mkdir(parents=True)
    _write(tmp_path / "eth" / "test", "0\t1\t0\t0\n10\t1\t1\t1\n")  # too short for a window
    with pytest.raises(DataError, match="eth_ucy/eth/test: no window"):
        EthUcy(tmp_path, "eth").load("test")
    with pytest.raises(DataError, match="unknown ETH/UCY scene"):
        EthUcy(tmp_path, "mars")
