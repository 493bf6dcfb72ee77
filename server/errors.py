"""Errors the services raise; the app turns each into a 4xx with its message."""

import math


class ServiceError(Exception):
    status_code = 400

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class NotFound(ServiceError):
    status_code = 404


class Conflict(ServiceError):
    """The request does not fit the participant's or study's current state."""

    status_code = 409


class Unauthorized(ServiceError):
    status_code = 401


class TooManyRequests(ServiceError):
    """Answered with ``Retry-After``: the whole seconds until the limit's window moves on."""

    status_code = 429

    def __init__(self, message: str, retry_after_seconds: float):
        super().__init__(message)
        self.retry_after = max(1, math.ceil(retry_after_seconds))
