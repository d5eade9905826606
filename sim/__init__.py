"""The simulated rig: damper and dyno physics on a virtual clock behind device emulators.

``sim.plant`` holds the physics (what the sensors would read), ``sim.devices`` the emulators
that speak the real wire protocols. Nothing in ``drivers`` or ``sequences`` imports this package.
"""
