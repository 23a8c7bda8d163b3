"""The streaming estimator with every scene option on, and the ``intentnav prior`` command."""

import numpy as np
import pytest

from intentnav.cli import main
from intentnav.errors import DataError
from intentnav.evaluation.ablation import ALL, Option
from intentnav.online.bagfeed import feed_bag
from intentnav.online.build import build_stream
from intentnav.online.stream import OnlineConfig
from intentnav.scene.prior import PriorConfig, TrackPrior


def test_prior_round_trips_and_foreign_files_are_refused(tmp_path):
    prior = TrackPrior.from_tracks([np.array([[0.0, 0.0], [1.0, 0.5]])], PriorConfig(floor=0.3, bandwidth=0.4))
    back = TrackPrior.load(prior.save(tmp_path / "p.npz"))
    pts = np.array([[0.0, 0.0], [0.5, 0.2], [9.0, 9.0]])
    np.testing.assert_array_equal(back.lookup(pts), prior.lookup(pts))
    assert back.cfg == prior.cfg
    (tmp_path / "x.npz").write_bytes(b"not a prior")
    with pytest.raises(DataError, match="not an intentnav prior"):
        TrackPrior.load(tmp_path / "x.npz")


def test_stream_with_every_option_on_estimates_along_a_bag(tmp_path, checkpoint, sim_bag):
    assert OnlineConfig().unseen == Option().unseen  # the paper's 0.5 unless asked
    prior = TrackPrior.from_tracks([np.array([[0.0, 0.0]])]).save(tmp_path / "prior.npz")
    cfg = OnlineConfig(
        memory=True, memory_trust=0.5, occlusion=True, occlusion_margin=1.0, footprint_radius=0.35,
        footprint_structures=True, path_spacing=0.25, beta=0.5, prior=str(prior), unseen=ALL.unseen,
    )  # fmt: skip
    stream = build_stream(checkpoint, "builtin", k=5, online=cfg, threaded=False)
    t = stream.estimator.trav_cfg
    assert t.occlusion and t.occlusion_margin == 1.0 and t.path_spacing == 0.25 and t.footprint_radius == 0.35
    assert t.memory_trust == 0.5 and t.outside_value == ALL.unseen and t.footprint_structures_only
    assert stream.prior is not None and stream.estimator.fusion.beta == 0.5
    stats = feed_bag(sim_bag, stream, rate=0.0)
    assert stats.summary()["estimates"] > 5 and stream.problems.total() == 0
    assert stream._frame is not None and stream._frame.free_space is not None
    assert stream._frame.free_space.shape == (64,)


def test_prior_command_builds_from_a_cache_and_never_overwrites_other_files(tmp_path, sim_bag, capsys):
    from intentnav.data.bags.cache import BuildConfig, build_dataset

    build_dataset([sim_bag] * 3, tmp_path / "cache", BuildConfig(split=(1, 1, 1)))
    out = tmp_path / "prior.npz"
    assert main(["prior", "--data", str(tmp_path / "cache"), "--out", str(out), "--floor", "0.1"]) == 0
    assert TrackPrior.load(out).cfg.floor == 0.1
    assert main(["prior", "--data", str(tmp_path / "cache"), "--out", str(out)]) == 0  # a prior: replaced
    mine = tmp_path / "notes.npz"
    mine.write_text("mine")
    capsys.readouterr()
    assert main(["prior", "--data", str(tmp_path / "cache"), "--out", str(mine)]) == 2
    assert "was not written by intentnav" in capsys.readouterr().err and mine.read_text() == "mine"
