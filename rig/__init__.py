"""rig: software for a damper dynamometer.

Core package: configuration, records, the engine, analysis (cycle identification), sinks and the
command line. Device drivers live in ``drivers``, campaign sequencing in ``sequences`` and the
simulated rig in ``sim``.
"""

__version__ = "0.1.0"
