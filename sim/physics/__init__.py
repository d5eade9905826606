"""Physics of the simulated rig: the damper on the dyno, with the effects real rigs show.

* :mod:`sim.physics.config` - ``[plant]`` of a sim config (damper laws, actuator, coil,
  sensors, and one table per optional effect);
* :mod:`sim.physics.plant` - :class:`PhysicsPlant`, the :class:`sim.plant.Plant` the device
  emulators and ``rig sim record`` drive;
* :mod:`sim.physics.kernel` - the compiled per-sample loop.

The equations are in ``docs/physics.md``.
"""

from sim.physics.config import EFFECTS, PlantConfig
from sim.physics.plant import PhysicsPlant, Trace

__all__ = ["EFFECTS", "PhysicsPlant", "PlantConfig", "Trace"]
