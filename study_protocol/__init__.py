"""The study as data: a validated, hashed protocol file (SPEC §3).

``load_protocol(path)`` returns a :class:`LoadedProtocol`; the server never hard-codes a number
the protocol holds.
"""

from study_protocol.loader import (
    DEFAULT_PROTOCOL,
    LoadedProtocol,
    Problem,
    ProtocolError,
    ResolvedArtefact,
    load_protocol,
    parse_protocol,
)
from study_protocol.schema import OPPONENT_TYPES, SURVEY_ITEMS, Protocol

__all__ = [
    "DEFAULT_PROTOCOL",
    "OPPONENT_TYPES",
    "SURVEY_ITEMS",
    "LoadedProtocol",
    "Problem",
    "Protocol",
    "ProtocolError",
    "ResolvedArtefact",
    "load_protocol",
    "parse_protocol",
]
