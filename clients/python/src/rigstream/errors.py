"""The errors the client raises: :class:`RigstreamError` and one subclass per kind of gRPC
status, carrying the server's status name and message, so callers catch what they can act on.
"""

from __future__ import annotations

import grpc


class RigstreamError(Exception):
    """An error the server returned: ``status`` is the gRPC code name, ``message`` its text."""

    def __init__(self, status: str, message: str) -> None:
        super().__init__(f"{status}: {message}")
        self.status = status
        self.message = message


class InvalidArgumentError(RigstreamError):
    """The request was malformed or named something that does not exist in it."""


class UnauthenticatedError(RigstreamError):
    """No or a bad token."""


class PermissionDeniedError(RigstreamError):
    """The token lacks the scope, or the object belongs to another tenant."""


class NotFoundError(RigstreamError):
    """The scene, character or asset does not exist for this tenant."""


class FailedPreconditionError(RigstreamError):
    """The request conflicts with the scene's state (e.g. stepping a running scene)."""


class ResourceExhaustedError(RigstreamError):
    """A rate limit or quota."""


class UnavailableError(RigstreamError):
    """The server is shutting down or unreachable."""


class StreamClosedError(RigstreamError):
    """The server ended a subscription (``code`` is the close code of docs/service.md)."""

    def __init__(self, code: int, reason: str) -> None:
        super().__init__("CLOSED", f"{code} {reason}")
        self.code = code


_BY_CODE: dict[grpc.StatusCode, type[RigstreamError]] = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgumentError,
    grpc.StatusCode.OUT_OF_RANGE: InvalidArgumentError,
    grpc.StatusCode.UNAUTHENTICATED: UnauthenticatedError,
    grpc.StatusCode.PERMISSION_DENIED: PermissionDeniedError,
    grpc.StatusCode.NOT_FOUND: NotFoundError,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPreconditionError,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhaustedError,
    grpc.StatusCode.UNAVAILABLE: UnavailableError,
}


def from_rpc_error(e: grpc.RpcError) -> RigstreamError:
    """The :class:`RigstreamError` of a failed gRPC call (its code picks the subclass)."""
    code = e.code()
    cls = _BY_CODE.get(code, RigstreamError)
    return cls(code.name, e.details() or "")
