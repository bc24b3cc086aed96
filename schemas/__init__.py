"""Wire contract of the stare services: message types, Zenoh keys, and the codec.

The folder ``schemas/`` installs as ``stare.schemas``. It imports msgspec only (no zenoh,
nothing else of stare): keys are plain strings, messages plain Structs, so the library's
loop (`stare.loop`) and the tests use them without a session.

    from stare.schemas import codec, keys
    from stare.schemas.messages import StepTracks
"""

from stare.schemas import codec, keys, messages
from stare.schemas.codec import (
    MAX_PAYLOAD_BYTES,
    DecodeError,
    decode,
    encode,
    from_builtins,
    to_builtins,
    validate,
)
from stare.schemas.messages import (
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
    Origin,
    ServiceStats,
    StepTracks,
    StreamLoss,
    StreamSeen,
    TrackBox,
    TrackEnded,
)
from stare.schemas.types import log_from_wire, log_to_wire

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
    "Origin",
    "ServiceStats",
    "StepTracks",
    "StreamLoss",
    "StreamSeen",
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
