"""Gray-box identification: the nominal CE 150 model's physical parameters fitted to rig data.

Public API: :func:`identify` (-> :class:`Identification`), :func:`output_error`,
:func:`save_graybox` / :func:`load_graybox` / :func:`load_graybox_delay` (``models/graybox/graybox.json``),
:class:`IdentifyParams` (the ``identify`` section), :class:`IdentificationError`.
Guide: docs/identification.md.
"""

from pipeline.identification.graybox import (FORMAT, GRAYBOX_FILE, Identification, IdentificationError, identify,
                                             load_graybox, load_graybox_delay, output_error, save_graybox)
from pipeline.identification.params import FITTABLE, IdentifyParams, IdentifySizes

__all__ = ["FITTABLE", "FORMAT", "GRAYBOX_FILE", "Identification", "IdentificationError", "IdentifyParams",
           "IdentifySizes", "identify", "load_graybox", "load_graybox_delay", "output_error", "save_graybox"]
