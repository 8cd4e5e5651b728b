"""Controllers designed from a model of the plant (seed paper 000, section 4; docs/control.md).

Modules: ``model`` (the NumPy view of a model with Jacobians), ``operating`` (operating points,
linearisation), ``polynomial`` (pole placement, scheduling, feedforward), ``lqi`` (LQI and the
EKF), ``mpc`` (box-DDP), ``design`` (every controller's tables, with the stability check),
``closed_loop`` (evaluation runs), ``params`` (the ``design`` section of params.yaml).
"""
