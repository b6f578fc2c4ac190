"""The one vocabulary of vreelab: limb names and order, stream names, ports, flags and track states.

Every other module imports these; none retypes them. The limb order is the tracker IDs' and the
position ports' order (thesis 5.2.1: left hand 2005, left foot 2006); the port table is the
design's wire protocol (thesis 5.2.1 "Data Transmission", 5.3; ``docs/protocol.md``).
"""

#: The four tracked limbs, in the order of the tracker IDs 1-4 and of every per-limb array.
LIMBS = ("left_hand", "left_foot", "right_hand", "right_foot")
#: The hands of the hand-pose streams (``hand/left``, ``hand/right``).
HANDS = ("left", "right")

#: Track state of a marker: a measurement of this frame was used.
MEASURED = "measured"
#: Track state of a marker: no measurement, the filter's prediction (the thesis' mid-frame value,
#: or through an occlusion of at most the filter's ``max_prediction_s``).
PREDICTED = "predicted"
#: Track state of a marker: not seen for longer than the filter predicts; no position.
LOST = "lost"
#: The track states, in this order.
TRACK_STATES = (MEASURED, PREDICTED, LOST)

#: The one-letter flag of each track state. ``Pos:`` and ``Pose:`` messages carry "M" or "P";
#: "L" marks a lost limb in the trackers' output arrays and is never sent (a lost limb sends
#: nothing).
FLAGS = {MEASURED: "M", PREDICTED: "P", LOST: "L"}
#: The flags a ``Pos:`` or ``Pose:`` message may carry.
WIRE_FLAGS = (FLAGS[MEASURED], FLAGS[PREDICTED])

#: The port table: port -> (stream name, message type). One stream per UDP port: raw IMU
#: samples for the magnetometer calibration (tracker ID 0), each tracker's orientation, each
#: limb's optical position, each hand's pose, each limb's fused pose.
PORTS = {2000: ("raw", "Raw")}
PORTS.update({2001 + k: (f"quat/{limb}", "Quat") for k, limb in enumerate(LIMBS)})
PORTS.update({2005 + k: (f"pos/{limb}", "Pos") for k, limb in enumerate(LIMBS)})
PORTS.update({2009 + k: (f"hand/{hand}", "Hand") for k, hand in enumerate(HANDS)})
PORTS.update({2011 + k: (f"pose/{limb}", "Pose") for k, limb in enumerate(LIMBS)})
#: stream name -> port.
STREAM_PORTS = {stream: port for port, (stream, _) in PORTS.items()}
