"""The flight case study (seed 001): Narendra and Memory Neuron networks of a helicopter's longitudinal
and lateral dynamics, from a simulated full-size helicopter's flight data recorder and from a real
PX4 flight log (docs/flight.md).

Modules: ``params`` (cases/flight/params.yaml), ``catalog`` (the known PX4 logs and their digests),
``px4`` (a PX4 log's channels on one grid, its windows), ``fit`` (training and scores), ``case``
(the pipeline's steps), ``report`` (reports/flight.html).
"""
