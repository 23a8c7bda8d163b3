"""intentnav: multi-modal, scene-compliant user intention estimation in navigation."""

__version__ = "0.1.0"
