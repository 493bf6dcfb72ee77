"""Rate limits, fixed windows counted in the database (so they hold across worker processes
and restarts).

- Moves, per participant: the count lives in the participant's row, which the move's unit of
  work holds locked from the moment the token is read (``SELECT ... FOR UPDATE``; SQLite's
  ``BEGIN IMMEDIATE``), so the count is written with the move; the unit of work commits it
  also when the move is refused, so refused moves count too (``server.play.machine``).
- Enrolments, per client address and study: a row per (study, keyed hash of the address),
  written under the study's lock that enrolment takes anyway. The address itself is not kept,
  and a row goes once its window has passed (at the next enrolment, or a withdrawal). An IPv6
  client counts per /64, the block one connection is usually given.
"""

from __future__ import annotations

import ipaddress
from datetime import datetime, timedelta

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from server.errors import TooManyRequests
from server.models import EnrolmentLimit, Study


def client_network(host: str) -> str:
    """What the enrolment limit counts for a client address: an IPv4 address, or the /64 of an
    IPv6 one (whose holder has the whole block); anything else (a test's "testclient") as is."""
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return host
    if address.version == 6:
        if address.ipv4_mapped is not None:
            return str(address.ipv4_mapped)
        return str(ipaddress.ip_network(f"{address}/64", strict=False))
    return str(address)


def forget_expired(session: Session, now: datetime, window: float) -> None:
    """Delete the enrolment counts whose window of ``window`` s has passed."""
    cutoff = now - timedelta(seconds=window)
    session.execute(
        delete(EnrolmentLimit)
        .where(EnrolmentLimit.window_start <= cutoff)
        .execution_options(synchronize_session=False)
    )


def spend_enrolment(
    session: Session, study: Study, address_sha256: str, now: datetime, limit: int, window: float
) -> None:
    """Count an enrolment request from one address (the study locked); 429 past ``limit``."""
    forget_expired(session, now, window)
    row = session.scalar(
        select(EnrolmentLimit).where(
            EnrolmentLimit.study_id == study.id, EnrolmentLimit.address_sha256 == address_sha256
        )
    )
    if row is None:
        row = EnrolmentLimit(study_id=study.id, address_sha256=address_sha256, count=0)
        session.add(row)
    if row.window_start is None or row.window_start <= now - timedelta(seconds=window):
        row.window_start, row.count = now, 0
    row.count += 1
    if row.count > limit:
        raise TooManyRequests(
            f"too many sign-ups from your network: at most {limit} in {window:g} s; "
            "please wait a minute and reload the page",
            _until_next_window(row.window_start, now, window),
        )


def _until_next_window(start: datetime, now: datetime, window: float) -> float:
    return (start + timedelta(seconds=window) - now).total_seconds()
