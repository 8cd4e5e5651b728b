"""The deploy stage's library: the controller bundle, its generated C, its verification, the target build.

Modules
-------
- :mod:`~pipeline.deploy.codegen` — the accepted designs and their model as static C tables over the
  control kernels (``pipeline/control/csrc``): ``rt_bundle.h`` / ``rt_bundle.c``;
- :mod:`~pipeline.deploy.bundle` — build ``dist/bundle/`` (manifest, tables, ONNX, C, test vectors),
  verify one (hashes, paths, plant, Ts: :class:`~pipeline.deploy.bundle.BundleError`), replay its test
  vectors through the float32 C and through onnxruntime;
- :mod:`~pipeline.deploy.target` — the Cortex-M4F cross-build and its flash / RAM.

Nothing here imports :mod:`pipeline.stages`; loading a bundle executes nothing from it (JSON, npz
without pickles, sha256).
"""
