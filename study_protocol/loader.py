"""Loading a protocol: validate it, hash its content, resolve its opponents to artefact files."""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError

from study_protocol.schema import ADAPTIVE, Protocol

#: The shipped protocols (default.json, pairs.json, robot.json).
STUDY_PROTOCOLS = Path(__file__).parent
DEFAULT_PROTOCOL = STUDY_PROTOCOLS / "default.json"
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
class Untrusted:
    """Where a protocol from outside (the experimenter's API) may take artefacts from: the
    shipped opponents and ``known`` ones (sha256 → file: those the server's studies already
    serve) by hash, and files inside ``folder`` by name. A reference to anything else is
    refused with one message that names neither the path nor why, so that the API cannot be
    used to probe the server's files."""

    folder: Path
    known: Mapping[str, Path] = field(default_factory=dict)


@dataclass(frozen=True)
class LoadedProtocol:
    protocol: Protocol
    sha256: str  # of the canonical JSON content: the same study reads the same hash
    artefacts: dict[str, tuple[ResolvedArtefact, ...]]

    @property
    def canonical_json(self) -> str:
        return canonical_json(self.protocol)


def canonical_json(protocol: Protocol) -> str:
    """The protocol as sorted, compact JSON. A web study leaves out ``kind`` and ``robot``, a
    study with no human block ``human``, and one without an adaptive block ``adaptive``
    (defaults it does not use), so its hash is the one it had before robot studies, human
    partners and adaptive opponents existed."""
    data = protocol.model_dump(mode="json")
    if not protocol.is_robot:
        del data["kind"], data["robot"]
    if not protocol.has_human_block:
        del data["human"]
    if ADAPTIVE not in protocol.blocks.opponents:
        del data["adaptive"]
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def _problems(error: ValidationError) -> tuple[Problem, ...]:
    return tuple(
        Problem(".".join(str(p) for p in e["loc"]), e["msg"].removeprefix("Value error, "))
        for e in error.errors()
    )


def parse_protocol(
    data: dict, base: Path | None = None, untrusted: Untrusted | None = None
) -> LoadedProtocol:
    """Validate protocol content (a parsed JSON object) and resolve its artefacts: file paths
    relative to ``base``, or, for a protocol from outside, only as ``untrusted`` allows."""
    try:
        protocol = Protocol.model_validate(data)
    except ValidationError as error:
        problems = _problems(error)
        lines = "; ".join(f"{p.field or 'protocol'}: {p.message}" for p in problems)
        raise ProtocolError(f"invalid protocol: {lines}", problems) from None
    content = canonical_json(protocol)
    artefacts = {}
    for kind in protocol.agent_types:
        try:
            refs = protocol.opponents[kind].artefacts
            artefacts[kind] = (
                _resolve_untrusted(kind, refs, untrusted)
                if untrusted is not None
                else _resolve(kind, refs, base or Path.cwd())
            )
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


def _manifest():
    from agents.opponent import MANIFEST, shipped_artefacts

    if not MANIFEST.exists():
        raise ProtocolError(
            f"the shipped opponents' manifest {MANIFEST} is missing: train or fetch the "
            "pretrained agents, or name artefact files in the protocol"
        )
    return shipped_artefacts(role="p2")


def _shipped(kind: str) -> tuple[ResolvedArtefact, ...]:
    found = [i for i in _manifest() if i.agent_type == kind]
    if not found:
        raise ProtocolError(f"the manifest ships no study opponent of type {kind}")
    return tuple(ResolvedArtefact(kind, i.sha256, i.path) for i in found)


def _shipped_path(kind: str, sha256: str) -> Path | None:
    infos = [i for i in _manifest() if i.sha256 == sha256]
    return infos[0].path if infos and infos[0].agent_type == kind else None


def _resolve(kind: str, refs, base: Path) -> tuple[ResolvedArtefact, ...]:
    """A protocol file's artefacts: as the file's author names them, any file they can read."""
    from agents.qtable import sha256_of

    if refs == "shipped":
        return _shipped(kind)
    resolved = []
    for ref in refs:
        if _SHA256.match(ref):
            path = _shipped_path(kind, ref)
            if path is None:
                raise ProtocolError(f"no shipped {kind} opponent has sha256 {ref}")
            digest = sha256_of(path)
        else:
            path = (base / ref).resolve() if "\x00" not in ref else None
            if path is None or not path.is_file():
                raise ProtocolError(f"{kind} artefact file {path or repr(ref)} does not exist")
            try:
                digest = _checked(kind, path)
            except _NotAnOpponent as problem:
                raise ProtocolError(f"{path} {problem}") from None
        resolved.append(ResolvedArtefact(kind, digest, path))
    return tuple(resolved)


def _resolve_untrusted(kind: str, refs, untrusted: Untrusted) -> tuple[ResolvedArtefact, ...]:
    """A protocol from outside: known hashes and files of the artefacts folder only, each
    refusal in words that say nothing of the server's files."""
    if refs == "shipped":
        return _shipped(kind)
    folder = untrusted.folder.resolve()
    resolved = []
    for number, ref in enumerate(refs, start=1):
        path = None
        if _SHA256.match(ref):
            path = _shipped_path(kind, ref) or untrusted.known.get(ref)
        elif "\x00" not in ref and "://" not in ref:
            candidate = (folder / ref).resolve()
            if candidate.is_relative_to(folder) and candidate.is_file():
                path = candidate
        try:
            if path is None:
                raise _NotAnOpponent("not found")
            digest = _checked(kind, path)
        except _NotAnOpponent:
            raise ProtocolError(
                f"{kind} artefact {number} is not one this server can serve as a {kind} "
                "opponent: give a shipped opponent's sha256, the sha256 of an artefact a study "
                "here already serves, or the name of a file in the server's artefacts folder"
            ) from None
        resolved.append(ResolvedArtefact(kind, digest, path))
    return tuple(resolved)


class _NotAnOpponent(Exception):
    """Why a file is not a study opponent of the kind asked for."""


def _checked(kind: str, path: Path) -> str:
    """The sha256 of a ``kind`` study opponent's file (read once); raises
    :class:`_NotAnOpponent` saying why it is not one."""
    try:
        digest, meta = _artefact_meta(path)
    except Exception as error:  # a broken file is the protocol author's problem, named here
        raise _NotAnOpponent(f"is not a readable artefact: {error}") from None
    if meta.get("agent_type") != kind or meta.get("role", "p2") != "p2":
        raise _NotAnOpponent(
            f"holds a {meta.get('agent_type')} agent ({meta.get('role')}), not a {kind} "
            "study opponent"
        )
    return digest


#: Metadata of the artefacts read so far, by the sha256 of their bytes: a protocol names the
#: same files each time it is checked (uploaded, then loaded by the server), and reading one
#: inflates its whole table to check it.
_META: dict[str, dict] = {}


def _artefact_meta(path: Path) -> tuple[str, dict]:
    """The file's sha256 and the artefact's metadata, its whole table read (a broken file
    raises) once per content."""
    from agents.qtable import load_artefact

    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    if digest not in _META:
        _, _META[digest] = load_artefact(path)
    return digest, dict(_META[digest])
