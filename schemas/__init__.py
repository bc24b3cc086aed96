"""Wire contract of the stare services: message types, Zenoh keys, and the codec.

``schemas`` does not import zenoh: keys are plain strings, messages plain Structs, so the
library and tests use them without a session.

    from schemas import codec, keys
    from schemas.messages import StepTracks
"""

from . import codec, keys, messages
from .codec import (
    MAX_PAYLOAD_BYTES,
    DecodeError,
    decode,
    encode,
    from_builtins,
    to_builtins,
    validate,
)
from .messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ActionLikelihoods,
    ActivityBelief,
    AttentionDecision,
    BeliefsDone,
    CandidateScore,
    Heartbeat,
    Image,
    Message,
    ServiceStats,
    StepTracks,
    TrackBox,
    TrackEnded,
)
from .types import log_from_wire, log_to_wire

__all__ = [
    "MAX_PAYLOAD_BYTES",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "ActionLikelihoods",
    "ActivityBelief",
    "AttentionDecision",
    "BeliefsDone",
    "CandidateScore",
    "DecodeError",
    "Heartbeat",
    "Image",
    "Message",
    "ServiceStats",
    "StepTracks",
    "TrackBox",
    "TrackEnded",
    "codec",
    "decode",
    "encode",
    "from_builtins",
    "keys",
    "log_from_wire",
    "log_to_wire",
    "messages",
    "to_builtins",
    "validate",
]
