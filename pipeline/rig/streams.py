"""The MCAP streams of a rig recording (docs/formats.md): one declaration used by every writer.

The logger, the gray-box generator and the closed-loop evaluation write these same topics, so
ingest reads them all the same way. Angles in rad, inputs in MU, times in s.
"""

from __future__ import annotations

from pipeline.logs.conventions import fixed_stream, json_stream

__all__ = ["SAMPLE", "REFERENCE", "EXCITATION", "EVENT", "SIM_STATE", "INPUT", "EVENT_KINDS", "TOPIC_SAMPLE",
           "TOPIC_REFERENCE", "TOPIC_EXCITATION", "TOPIC_EVENT", "TOPIC_SIM_STATE", "TOPIC_INPUT"]

TOPIC_SAMPLE = "/rig/sample"
TOPIC_REFERENCE = "/rig/reference"
TOPIC_EXCITATION = "/rig/excitation"
TOPIC_EVENT = "/rig/event"
TOPIC_SIM_STATE = "/sim/state"
TOPIC_INPUT = "/rig/input"

#: One sample of the rig per Ts: what the device measured, applied and aimed at.
SAMPLE = fixed_stream(
    "rigtwin_msgs/msg/RigSample",
    [
        ("k", "uint32", "sample"),
        ("segment", "uint16", ""),
        ("flags", "uint16", ""),
        ("device_time", "float64", "s"),
        ("psi", "float64", "rad"),
        ("phi", "float64", "rad"),
        ("enc_psi", "int32", "count"),
        ("enc_phi", "int32", "count"),
        ("u_m", "float64", "MU"),
        ("u_t", "float64", "MU"),
        ("psi_ref", "float64", "rad"),
        ("phi_ref", "float64", "rad"),
    ],
)

#: A reference the host sent, applying from sample k on.
REFERENCE = fixed_stream(
    "rigtwin_msgs/msg/RigReference",
    [("k", "uint32", "sample"), ("segment", "uint16", ""), ("psi_ref", "float64", "rad"), ("phi_ref", "float64", "rad")],
)

#: An input excitation the host sent (protocol 7.10), added to the onboard controller's inputs
#: from sample k on; written when it changes. The applied inputs are Sample.u_m / u_t.
EXCITATION = fixed_stream(
    "rigtwin_msgs/msg/RigExcitation",
    [("k", "uint32", "sample"), ("segment", "uint16", ""), ("du_m", "float64", "MU"), ("du_t", "float64", "MU")],
)

#: Host input (mode 3): the inputs the host's controller computed from sample k (applied by the
#: device from k + 1 on) and the controller's compute time.
INPUT = fixed_stream(
    "rigtwin_msgs/msg/HostInput",
    [("k", "uint32", "sample"), ("segment", "uint16", ""), ("u_m", "float64", "MU"), ("u_t", "float64", "MU"),
     ("compute_time", "float64", "s")],
)

#: A simulator's true state (nominal 6-state form) at sample k.
SIM_STATE = fixed_stream(
    "rigtwin_msgs/msg/SimState",
    [
        ("k", "uint32", "sample"),
        ("segment", "uint16", ""),
        ("omega_m", "float64", "MU"),
        ("psi", "float64", "rad"),
        ("dpsi", "float64", "rad/s"),
        ("omega_t", "float64", "MU"),
        ("dphi", "float64", "rad/s"),
        ("phi", "float64", "rad"),
    ],
)

EVENT_KINDS = ("start", "stop", "lock", "unlock", "fault", "crc_error", "frame_error", "gap", "disconnect",
               "reconnect", "nack", "segment", "foreign", "device_restart", "experiment_lost")

EVENT = json_stream(
    "rigtwin_msgs/RigEvent",
    {
        "kind": {"type": "string", "enum": list(EVENT_KINDS)},
        "k": {"type": "integer", "description": "sample index the event refers to (-1: none)"},
        "segment": {"type": "integer"},
        "detail": {"type": "string"},
        "count": {"type": "integer", "description": "samples or frames concerned (gaps, losses)"},
    },
    required=["kind", "detail"],
)
