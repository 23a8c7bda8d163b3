"""``intentnav reproduce``: the paper end to end, stage by stage, with a report (``pipeline``);
the cached-stage engine (``engine``), the run's settings (``config``) and the pieces its stages
run in worker processes (``workers``)."""

from intentnav.reproduce.config import ReproduceConfig
from intentnav.reproduce.pipeline import Pipeline
from intentnav.reproduce.workers import evaluate_seeds

__all__ = ["Pipeline", "ReproduceConfig", "evaluate_seeds"]
