"""Loading a protocol: validate it, hash its content, resolve its opponents to artefact files."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from study_protocol.schema import Protocol

DEFAULT_PROTOCOL = Path(__file__).parent / "default.json"
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a protocol: where (a dotted path such as ``blocks.rounds``; empty
    for the protocol as a whole) and the schema's message."""

    field: str
    message: str


class ProtocolError(ValueError):
    """A protocol that cannot be used, with a message that names the problem (and each problem
    by its field, for a form to show beside it)."""

    def __init__(self, message: str, problems: tuple[Problem, ...] = ()):
        super().__init__(message)
        self.problems = problems or (Problem("", message),)


@dataclass(frozen=True)
class ResolvedArtefact:
    opponent_type: str
    sha256: str
    path: Path


@dataclass(frozen=True)
class LoadedProtocol:
    protocol: Protocol
    sha256: str  # of the canonical JSON content: the same study reads the same hash
    artefacts: dict[str, tuple[ResolvedArtefact, ...]]

    @property
    def canonical_json(self) -> str:
        return canonical_json(self.protocol)


def canonical_json(protocol: Protocol) -> str:
    return json.dumps(protocol.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))


def _problems(error: ValidationError) -> tuple[Problem, ...]:
    return tuple(
        Problem(".".join(str(p) for p in e["loc"]), e["msg"].removeprefix("Value error, "))
        for e in error.errors()
    )


def parse_protocol(data: dict, base: Path | None = None) -> LoadedProtocol:
    """Validate protocol content (a parsed JSON object) and resolve its artefacts."""
    try:
        protocol = Protocol.model_validate(data)
    except ValidationError as error:
        problems = _problems(error)
        lines = "; ".join(f"{p.field or 'protocol'}: {p.message}" for p in problems)
        raise ProtocolError(f"invalid protocol: {lines}", problems) from None
    content = canonical_json(protocol)
    artefacts = {}
    for kind in protocol.blocks.opponents:
        try:
            artefacts[kind] = _resolve(kind, protocol.opponents[kind].artefacts, base or Path.cwd())
        except ProtocolError as error:
            raise ProtocolError(
                str(error), (Problem(f"opponents.{kind}.artefacts", str(error)),)
            ) from None
    return LoadedProtocol(protocol, hashlib.sha256(content.encode()).hexdigest(), artefacts)


def load_protocol(path: Path | str | None = None) -> LoadedProtocol:
    path = Path(path) if path else DEFAULT_PROTOCOL
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ProtocolError(f"protocol file {path} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ProtocolError(f"protocol file {path} is not valid JSON: {error}") from None
    except OSError as error:
        raise ProtocolError(f"protocol file {path} cannot be read: {error.strerror}") from None
    if not isinstance(data, dict):
        raise ProtocolError(f"protocol file {path} must hold a JSON object")
    return parse_protocol(data, base=path.parent)


def _resolve(kind: str, refs, base: Path) -> tuple[ResolvedArtefact, ...]:
    from agents.opponent import MANIFEST, shipped_artefacts
    from agents.qtable import sha256_of

    def manifest():
        if not MANIFEST.exists():
            raise ProtocolError(
                f"the shipped opponents' manifest {MANIFEST} is missing: train or fetch the "
                "pretrained agents, or name artefact files in the protocol"
            )
        return shipped_artefacts(role="p2")

    if refs == "shipped":
        found = [i for i in manifest() if i.agent_type == kind]
        if not found:
            raise ProtocolError(f"the manifest ships no study opponent of type {kind}")
        return tuple(ResolvedArtefact(kind, i.sha256, i.path) for i in found)
    resolved = []
    for ref in refs:
        if _SHA256.match(ref):
            infos = [i for i in manifest() if i.sha256 == ref]
            if not infos or infos[0].agent_type != kind:
                raise ProtocolError(f"no shipped {kind} opponent has sha256 {ref}")
            path = infos[0].path
        else:
            path = (base / ref).resolve()
            if not path.is_file():
                raise ProtocolError(f"{kind} artefact file {path} does not exist")
            _check_type(kind, path)
        resolved.append(ResolvedArtefact(kind, sha256_of(path), path))
    return tuple(resolved)


def _check_type(kind: str, path: Path) -> None:
    from agents.qtable import load_artefact

    try:
        _, meta = load_artefact(path)
    except Exception as error:  # a broken file is the protocol author's problem, named here
        raise ProtocolError(f"{path} is not a readable artefact: {error}") from None
    if meta.get("agent_type") != kind or meta.get("role", "p2") != "p2":
        raise ProtocolError(
            f"{path} holds a {meta.get('agent_type')} agent ({meta.get('role')}), not a {kind} "
            "study opponent"
        )
