"""Benchmarks whose numbers are committed under ``benchmarks/results/``, one module per suite
(``intentnav benchmark <suite>``): ``eth_ucy``, ``eth_ucy_scene``, ``inference``,
``simulation``, ``faults``, ``fuzz``, ``soak``, ``online``, ``scene_options``. They share
``runner``: pieces run in their own processes, merged into one table written as Markdown and
JSON. A new suite is a module here with a ``run(...)`` and a line in ``SUITES``; the CLI
dispatches on it."""

SUITES = ("eth-ucy", "eth-ucy-scene", "inference", "simulation", "faults", "fuzz", "soak", "online", "scene-options")
