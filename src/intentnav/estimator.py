"""The public API a shared-control loop calls: ``IntentEstimator.estimate``.

    est = IntentEstimator(load_model("runs/x/best.pt"), segmenter)
    out = est.estimate(past, image, camera)   # past (M, 2) metres, world frame
    out.trajectories                          # (k, N, 2) metres, world frame

Frames: ``past`` and the returned trajectories are ground-plane positions in the world frame
in which ``camera`` is posed; one step is the motion model's training period.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from intentnav import checks
from intentnav.errors import DataError
from intentnav.fusion.rejection import FusionConfig, FusionResult, rejection_sample
from intentnav.geometry.camera import Camera
from intentnav.model.motion import (
    MotionModel,
    neighbour_features,
    require_kinematics,
    sample_futures,
    sample_offsets,
)
from intentnav.scene.memory import GroundMemory
from intentnav.scene.prior import TrackPrior
from intentnav.scene.segmenters import Segmenter, check_image, check_probs
from intentnav.scene.traversability import (
    TraversabilityConfig,
    free_space_rows,
    trajectory_likelihood,
    traversability_map,
    traversable_indices,
    waypoint_likelihood,
)


@dataclass
class Estimate:
    """One window's intentions and diagnostics.

    trajectories: (k, N, 2) metres, world frame: k equally probable, scene-compliant futures.
    likelihood: (k,) their scene likelihood P(X~ | I) (up to scale).
    proposals: proposals drawn from the motion model; accepted: genuinely accepted (k unless capped).
    acceptance_rate: acceptances / proposals over every proposal drawn (the last round of 32
        may accept more than the k kept), an unbiased estimate of E[P(X~ | I)] under the motion model.
    capped: the proposal cap was hit (fallback used).
    rejected: (R, N, 2) metres, the rejected proposals, for plotting.
    traversability: (H, W) float32 P(traversable) of the image.
    """

    trajectories: np.ndarray
    likelihood: np.ndarray
    proposals: int
    accepted: int
    acceptance_rate: float
    capped: bool
    rejected: np.ndarray
    traversability: np.ndarray


class IntentEstimator:
    """A motion model (the GAN, the flow or a baseline), a segmenter and the traversability
    and fusion settings.

    ``segmenter`` may be None when traversability maps are always given precomputed.
    """

    def __init__(
        self,
        motion: MotionModel,
        segmenter: Segmenter | None,
        traversability: TraversabilityConfig = TraversabilityConfig(),
        fusion: FusionConfig = FusionConfig(),
    ) -> None:
        if not isinstance(motion, MotionModel):
            raise DataError(f"the motion model must be an intentnav MotionModel, got {type(motion).__name__}")
        self.motion = motion
        self.segmenter = segmenter
        self.trav_cfg = traversability
        self.fusion = fusion
        labels = None if segmenter is None else tuple(segmenter.labels)
        self.trav_idx = None if labels is None else traversable_indices(labels, traversability.traversable)
        # with occlusion awareness: the ground and structure classes of the free-space rows
        self.free_idx = (
            (traversable_indices(labels, traversability.ground), traversable_indices(labels, traversability.structures))
            if labels and traversability.occlusion
            else None
        )

    def segment(self, image: np.ndarray, camera: Camera | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """(H, W) float32 P(traversable) of an image (taken by ``camera``, whose size it must
        have, when given), and with occlusion awareness its (W,) free-space rows (else None)."""
        if self.segmenter is None or self.trav_idx is None:
            raise DataError("this estimator has no segmenter; pass a traversability map")
        shape = np.asarray(image).shape[:2]
        if camera is not None and shape != (camera.height, camera.width):
            raise DataError(
                f"image is {shape[1]} x {shape[0]} pixels but the camera is {camera.width} x {camera.height}"
            )
        groups = [self.trav_idx, *(self.free_idx or ())]
        fast = getattr(self.segmenter, "class_sums", None)  # a segmenter's own shortcut, if it has one
        if callable(fast):
            sums = np.asarray(fast(image, groups))
            if sums.shape != (len(groups), *shape):
                raise DataError(f"segmenter's class sums are {sums.shape}, expected {(len(groups), *shape)}")
        else:
            probs = check_probs(self.segmenter(image), tuple(self.segmenter.labels), shape)
            sums = np.stack([traversability_map(probs, idx) for idx in groups])
        trav = checks.traversability(sums[0])
        return trav, None if len(groups) == 1 else free_space_rows(sums[1], sums[2])

    def propose(
        self,
        past: np.ndarray,
        k: int,
        seed: int | torch.Generator | None = 0,
        group: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
    ) -> np.ndarray:
        """Scene-free samples of P(X~ | X): past (B, M, 2) -> (B, k, N, 2) metres; ``group``
        (B,) and ``kinematics`` (B, 3) as in ``sample_futures``."""
        return sample_futures(self.motion, past, k, seed, group=group, kinematics=kinematics)

    def estimate(
        self,
        past: np.ndarray,
        image: np.ndarray | None,
        camera: Camera,
        traversability: np.ndarray | None = None,
        seed: int | None = None,
        memory: GroundMemory | None = None,
        free_space: np.ndarray | None = None,
        prior: TrackPrior | None = None,
        kinematics: np.ndarray | None = None,
    ) -> Estimate:
        """k scene-compliant intentions for one window.

        past: (M, 2) metres, world frame, the last M positions at the model's step.
        kinematics: (3,) the vehicle's odometry now (``data.tracks.odometry_kinematics``: yaw
            rad, yaw rate rad/s, forward speed m/s), needed by a model trained with them.
        image: (H, W, 3) uint8 RGB from ``camera``; or None with a precomputed
            ``traversability`` (H, W) map (e.g. from a segmenter running on its own thread)
            and, with occlusion awareness, its (W,) ``free_space`` rows.
        memory: a GroundMemory of earlier frames for waypoints outside the view;
        prior: a TrackPrior learned from where trajectories went (see scene.traversability).
        """
        past = checks.positions(past, (self.motion.obs_len, 2))
        if not isinstance(camera, Camera):
            raise DataError(f"camera must be an intentnav Camera, got {type(camera).__name__}")
        camera.require_ground()
        if traversability is None:
            if image is None:
                raise DataError("estimate needs an image or a traversability map")
            traversability, free_space = self.segment(check_image(image), camera)
        else:
            traversability = checks.traversability(traversability)
            if traversability.shape != (camera.height, camera.width):
                raise DataError(f"traversability map {traversability.shape} does not match the camera")
        res = self.estimate_batch(
            past[None],
            traversability[None],
            [camera],
            seed=seed,
            keep_rejected=True,
            memory=memory,
            free_space=None if free_space is None else np.asarray(free_space)[None],
            prior=prior,
            kinematics=None if kinematics is None else np.asarray(kinematics, dtype=np.float64).reshape(1, -1),
        )
        assert res.rejected is not None
        return Estimate(
            trajectories=res.samples[0],
            likelihood=res.likelihood[0],
            proposals=int(res.proposals[0]),
            accepted=int(res.accepted[0]),
            acceptance_rate=float(res.acceptance_rate[0]),
            capped=bool(res.capped[0]),
            rejected=res.rejected[0],
            traversability=traversability,
        )

    def estimate_batch(
        self,
        past: np.ndarray,
        maps: np.ndarray,
        cameras: Sequence[Camera],
        map_index: np.ndarray | None = None,
        seed: int | None = None,
        keep_rejected: bool = False,
        memory: GroundMemory | None = None,
        free_space: np.ndarray | None = None,
        prior: TrackPrior | None = None,
        group: np.ndarray | None = None,
        kinematics: np.ndarray | None = None,
        neighbours: np.ndarray | None = None,
    ) -> FusionResult:
        """Rejection sampling for B windows at once (for evaluation).

        past: (B, M, 2) metres, world frame; maps: (T, H, W) traversability; cameras: B
        cameras (window b's image); map_index: (B,) which map each window uses (default: map
        b). Proposals are scored relative to each window's current position, so the result
        does not depend on where the world frame's origin lies. ``memory``: waypoints outside
        the view are scored from what it remembers there (0.5 only where it knows nothing);
        ``free_space`` (T, W): the maps' free-space rows, needed with occlusion awareness;
        ``prior``: a TrackPrior (see scene.traversability for how each is used); ``group``
        (B,): windows observed together, the neighbours of a model that takes them (each
        window's proposals are still its own draws); ``neighbours`` (B, J, 5): those
        features precomputed (``model.motion.neighbour_features``, e.g. from a larger set than
        these windows) instead; ``kinematics`` (B, 3): the vehicle's odometry
        (``WindowSet.kinematics``), for a model trained with them.
        """
        cfg = self.fusion if seed is None else dataclasses.replace(self.fusion, seed=seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        past = checks.positions(past, (None, self.motion.obs_len, 2))
        maps = checks.traversability(maps, "traversability maps")
        if maps.ndim != 3:
            raise DataError(f"traversability maps must be (T, H, W), got {maps.shape}")
        if maps.shape[0] == 0:
            raise DataError("traversability maps: none given (shape (0, H, W))")
        current = past[:, -1]
        if not isinstance(cameras, list | tuple) or not all(isinstance(c, Camera) for c in cameras):
            raise DataError("cameras must be a list or tuple of intentnav Cameras, one per window")
        if len(cameras) != past.shape[0]:
            raise DataError(f"{len(cameras)} cameras for {past.shape[0]} windows")
        for cam in cameras:
            cam.require_ground()
        g = np.stack([cam.relative_to(c) for cam, c in zip(cameras, current, strict=True)])
        idx_map = np.arange(past.shape[0]) if map_index is None else np.asarray(map_index)
        if (
            idx_map.shape != (past.shape[0],)
            or not np.issubdtype(idx_map.dtype, np.integer)
            or (idx_map.size and (idx_map.min() < 0 or idx_map.max() >= maps.shape[0]))
        ):
            raise DataError(f"map_index must be ({past.shape[0]},) whole numbers in [0, {maps.shape[0]})")
        if any((cam.height, cam.width) != maps.shape[1:] for cam in cameras):
            raise DataError(f"traversability maps {maps.shape[1:]} do not match the cameras' image size")
        if self.trav_cfg.occlusion and free_space is None:
            raise DataError("occlusion awareness needs the maps' free-space rows (re-run `intentnav segment`)")

        feats = neighbours
        if feats is None and self.motion.neighbours:
            feats = neighbour_features(past, group, self.motion.neighbours)
        kin = require_kinematics(self.motion, kinematics, past.shape[0])

        def propose(active: np.ndarray, n: int) -> np.ndarray:
            return sample_offsets(
                self.motion,
                past[active],
                n,
                gen,
                neighbours=None if feats is None else feats[active],
                kinematics=None if kin is None else kin[active],
            )

        def likelihood(active: np.ndarray, props: np.ndarray) -> np.ndarray:
            wl = waypoint_likelihood(
                props, g[active], maps, idx_map[active], self.trav_cfg, memory, current[active], free_space, prior
            )
            return trajectory_likelihood(wl)

        res = rejection_sample(propose, likelihood, past.shape[0], cfg, keep_rejected)
        res.samples = res.samples + current[:, None, None]
        if res.rejected is not None:
            res.rejected = [r + c for r, c in zip(res.rejected, current, strict=True)]
        return res
