"""Experiments on the rig: designs, excitation signals and the data-collection controller.

- :mod:`pipeline.experiments.designs` — experiment design files -> seeded reference plans;
- :mod:`pipeline.experiments.excitation` — reference signal generators;
- :mod:`pipeline.experiments.controller` — :class:`DataCollectionController`, the documented
  stand-in (feedforward + PID, docs/ce150_reference.md section 8) for the seed paper's
  unpublished "modified polynomial controller", with the three modes of the seed paper's
  experiments (both axes / azimuth locked / elevation locked).

Importing this package has no side effects and imports no submodule.
"""
