"""``rig diagnose``: locate a model-recording mismatch, name the missing physics, model it.

* :mod:`rig.diagnose.cases` prepares each recording (steady window, kinematics, baseline NVEP);
* :mod:`rig.diagnose.model` is the NVEP extended by the rig and damper effects;
* :mod:`rig.diagnose.locate` decomposes a residual by test, phase, harmonic and time;
* :mod:`rig.diagnose.candidates` is the candidate library (:mod:`rig.diagnose.profile` the
  profile numerics it shares);
* :mod:`rig.diagnose.select` weighs the evidence and selects effects forward.

``docs/diagnose.md`` describes the method.
"""
