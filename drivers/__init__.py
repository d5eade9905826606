"""Device drivers and pure codecs: the dyno actuator, the DAQ and the coil supply.

Drivers are handed their transports; they never open ports themselves and never import ``sim``.
"""
