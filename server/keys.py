"""The server's secret, kept outside the database, and what is keyed with it.

Participant tokens are derived from a study's key (a repeated enrolment gets the same token
again), and what the server keeps of a person's recruitment id or network address is a keyed
hash, never the value. A key stored in the same database as those hashes would protect
nothing from someone holding a copy of it: an IPv4 address is one of 2³² guesses, and the
tokens could be derived again. So each study's key is derived from the server's secret and the
study's own salt (``studies.token_key``); the secret lives in a file of its own (0600, made at
the first start) or in ``CORRIDOR_SECRET_KEY``, and a database backup alone holds neither.

Studies made before the secret existed kept their key in the database
(``studies.key_in_database``); they go on with it, so that their participants' tokens and their
withdrawal log still match.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import secrets
from pathlib import Path

from sqlalchemy.engine import make_url


def token_hash(token: str) -> str:
    """What the database keeps of a participant's token: its SHA-256, in hex."""
    return hashlib.sha256(token.encode()).hexdigest()


#: Bytes of a new secret; a secret given in the environment must be at least this long.
SECRET_BYTES = 32


class SecretError(ValueError):
    """The secret cannot be read or is too short (the message names the file or variable)."""


def default_key_file(database_url: str) -> Path:
    """Where the secret is kept unless told: beside a SQLite file (``study.sqlite.key``), else
    ``corridor.key`` in the working folder."""
    url = make_url(database_url)
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        return Path(url.database + ".key")
    return Path("corridor.key")


def private_file(path: Path) -> None:
    """Make ``path`` readable by its owner only (0600), creating it empty if missing."""
    if not path.exists():
        os.close(os.open(path, os.O_CREAT | os.O_WRONLY, 0o600))
    if path.stat().st_mode & 0o077:
        path.chmod(0o600)


class ServerKey:
    """The server's secret, and the study keys, tokens and hashes made with it."""

    def __init__(self, secret: bytes):
        if len(secret) < SECRET_BYTES:
            raise SecretError(f"the server's secret must be at least {SECRET_BYTES} bytes")
        self._secret = secret

    @classmethod
    def load(cls, secret_hex: str | None, key_file: Path) -> ServerKey:
        """The secret of ``CORRIDOR_SECRET_KEY`` (hex) if set, else of ``key_file``, which is
        made (0600, a new random secret) if it does not exist yet."""
        if secret_hex:
            try:
                return cls(bytes.fromhex(secret_hex.strip()))
            except ValueError as error:
                raise SecretError(
                    f"CORRIDOR_SECRET_KEY must be {2 * SECRET_BYTES} or more hex digits: {error}"
                ) from None
        try:
            descriptor = os.open(key_file, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
        except FileExistsError:
            pass
        except OSError as error:
            raise SecretError(f"cannot create the key file {key_file}: {error.strerror}") from None
        else:
            with os.fdopen(descriptor, "w") as file:
                file.write(secrets.token_hex(SECRET_BYTES) + "\n")
        try:
            private_file(key_file)
            text = key_file.read_text().strip()
        except OSError as error:
            raise SecretError(f"cannot read the key file {key_file}: {error.strerror}") from None
        try:
            return cls(bytes.fromhex(text))
        except ValueError:
            raise SecretError(f"the key file {key_file} does not hold a hex secret") from None

    def study_key(self, study) -> bytes:
        if study.key_in_database:
            return bytes.fromhex(study.token_key)
        return hmac.new(self._secret, b"study:" + study.token_key.encode(), "sha256").digest()

    def keyed_hash(self, study, purpose: str, value: str) -> str:
        """A hash of ``value`` that only this server's secret gives, per study and purpose."""
        message = f"{purpose}:{value}".encode()
        return hmac.new(self.study_key(study), message, hashlib.sha256).hexdigest()

    def derive_token(self, study, public_id: str) -> str:
        """The participant's bearer token, the same each time: a repeated enrolment gets it
        again. The database keeps only the token's hash."""
        digest = bytes.fromhex(self.keyed_hash(study, "token", public_id))
        return base64.urlsafe_b64encode(digest[:24]).decode()
