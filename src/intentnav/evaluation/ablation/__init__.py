"""The scene model's options beside the paper's rule, on one bag's windows (the ablation of
``benchmark scene-options`` and of the reproduce report).

Options (each against the paper's rule on the same windows, seeds and proposals):
- ``path`` (``TraversabilityConfig.path_spacing``): each segment between waypoints checked too;
- ``memory`` (``scene.memory.GroundMemory``): waypoints outside the view scored from what the
  earlier frames of the bag saw there;
- ``footprint`` (``TraversabilityConfig.footprint_radius``): a circle as wide as the vehicle
  checked around each point, not only the point;
- ``occlusion`` (``TraversabilityConfig.occlusion``): waypoints behind the free-space boundary
  count as unseen, not blocked;
- ``prior`` (``scene.prior.TrackPrior``): where the training bags' rider went, combined with
  the segmentation (``prior_combine``);
- ``beta`` (``FusionConfig.beta``): soft acceptance with probability L^beta, from beta = 0 (no
  scene: the proposals) through 1 (the paper's) to 3 (``BETAS``; ``beta_sweep`` is the
  trade-off curve);
- ``all``: every option on.
Windows are fused one by one in time order (the memory needs the frames before each window)
with per-window seeds shared by every option, so the rows are paired.

Per option: ADE/FDE of the random, mean and min_k selections, the acceptance rate, the
*violation rate* (where the world is known, the simulator: the share of accepted waypoints,
and of their segments checked every 0.25 m, on ground that is not traversable), min_k ADE on
the windows whose true future leaves the camera's view, and how the option scores the *true*
futures: the share of true waypoints scored 0, and of those the paper's rule scores 0, the share
it recovers (scores above 0) — all of them, and those hidden behind an occluder.
"""

from intentnav.evaluation.ablation.markdown import table_markdown
from intentnav.evaluation.ablation.options import (
    ALL,
    ALL_GAN,
    BETAS,
    COMBINATIONS,
    FOOTPRINT,
    GAN_CENTRE,
    GRID_CENTRE,
    GRID_CENTRES,
    HIDDEN_MARGIN,
    PATH_SPACING,
    PRIOR,
    Option,
    grid_moves,
    options,
    with_footprint,
)
from intentnav.evaluation.ablation.reproduce_part import reproduce_world, run_reproduce_part, split_options
from intentnav.evaluation.ablation.runs import (
    RECOVERED_KINDS,
    beta_sweep,
    fuse_by_moment,
    fuse_in_time_order,
    hidden_truth,
    option_row,
    out_of_view,
    recovered_cases,
    run_options,
    summary,
    training_prior,
)

__all__ = [
    "ALL",
    "ALL_GAN",
    "BETAS",
    "COMBINATIONS",
    "FOOTPRINT",
    "GAN_CENTRE",
    "GRID_CENTRE",
    "GRID_CENTRES",
    "HIDDEN_MARGIN",
    "PATH_SPACING",
    "PRIOR",
    "RECOVERED_KINDS",
    "Option",
    "beta_sweep",
    "fuse_by_moment",
    "fuse_in_time_order",
    "grid_moves",
    "hidden_truth",
    "option_row",
    "options",
    "out_of_view",
    "recovered_cases",
    "reproduce_world",
    "run_options",
    "run_reproduce_part",
    "split_options",
    "summary",
    "table_markdown",
    "training_prior",
    "with_footprint",
]
