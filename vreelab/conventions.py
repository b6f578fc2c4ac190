"""The one vocabulary of vreelab: limb names and order, stream names, ports, flags and track states.

Every other module imports these; none retypes them. The limb order is the tracker IDs' and the
position ports' order (thesis 5.2.1: left hand 2005, left foot 2006); the port table is the
design's wire protocol (thesis 5.2.1 "Data Transmission", 5.3; ``docs/protocol.md``).
"""

#: The four tracked limbs, in the order of the tracker IDs 1-4 and of every per-limb array.
LIMBS = ("left_hand", "left_foot", "right_hand", "right_foot")
#: Indices into :data:`LIMBS` of the hands and of the feet.
HAND_INDICES = tuple(i for i, limb in enumerate(LIMBS) if limb.endswith("_hand"))
FOOT_INDICES = tuple(i for i, limb in enumerate(LIMBS) if limb.endswith("_foot"))
#: The side of each limb of :data:`LIMBS`, "left" or "right".
LIMB_SIDES = tuple(limb.partition("_")[0] for limb in LIMBS)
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
FLAGS = dict(zip(TRACK_STATES, ("M", "P", "L"), strict=True))
#: The flags a ``Pos:`` or ``Pose:`` message may carry.
WIRE_FLAGS = (FLAGS[MEASURED], FLAGS[PREDICTED])

#: The first port of the wire protocol (the raw IMU stream); the others follow at fixed offsets,
#: so shifting this one (``--base-port``) shifts the whole table.
BASE_PORT = 2000

#: The port table: port -> (stream name, message type). One stream per UDP port: raw IMU
#: samples for the magnetometer calibration (tracker ID 0), each tracker's orientation, each
#: limb's optical position, each hand's pose, each limb's fused pose.
#: limb -> its orientation stream (``Quat`` messages), limb -> its optical position stream
#: (``Pos``), hand -> its hand-pose stream (``Hand``), in the order of LIMBS and HANDS.
ORIENTATION_STREAMS = {limb: f"quat/{limb}" for limb in LIMBS}
POSITION_STREAMS = {limb: f"pos/{limb}" for limb in LIMBS}
HAND_STREAMS = {hand: f"hand/{hand}" for hand in HANDS}
#: limb -> its fused 6-DoF pose stream (``Pose``).
POSE_STREAMS = {limb: f"pose/{limb}" for limb in LIMBS}
PORTS = {BASE_PORT: ("raw", "Raw")}
PORTS.update({BASE_PORT + 1 + k: (ORIENTATION_STREAMS[limb], "Quat") for k, limb in enumerate(LIMBS)})
PORTS.update({BASE_PORT + 5 + k: (POSITION_STREAMS[limb], "Pos") for k, limb in enumerate(LIMBS)})
PORTS.update({BASE_PORT + 9 + k: (HAND_STREAMS[hand], "Hand") for k, hand in enumerate(HANDS)})
PORTS.update({BASE_PORT + 11 + k: (POSE_STREAMS[limb], "Pose") for k, limb in enumerate(LIMBS)})
#: stream name -> port.
STREAM_PORTS = {stream: port for port, (stream, _) in PORTS.items()}
