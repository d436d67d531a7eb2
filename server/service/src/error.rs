//! The service crate's one error type, and how it maps to gRPC statuses, HTTP statuses and
//! the JSON error shape (docs/service.md, "Errors"), and to WebSocket close codes.

use thiserror::Error;

/// Why a request was refused. Each variant names what to change.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ServiceError {
    /// The request is malformed or names something invalid: fix the field named.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// No valid credentials: send `Authorization: Bearer <token>` (or a WebSocket ticket).
    #[error("unauthenticated: {0}")]
    Unauthenticated(String),
    /// The token is valid but lacks the scope, or the object belongs to another tenant.
    #[error("permission denied: {0}")]
    PermissionDenied(String),
    /// The scene, character, asset or tenant does not exist (for this tenant).
    #[error("not found: {0}")]
    NotFound(String),
    /// A body, upload or message is over its size limit: send less.
    #[error("too large: {0}")]
    TooLarge(String),
    /// Too many requests or messages per second: retry after a pause.
    #[error("rate limited: {0}")]
    RateLimited(String),
    /// A per-tenant quota (scenes, characters, subscribers, upload bytes) is used up.
    #[error("quota exceeded: {0}")]
    QuotaExceeded(String),
    /// The request conflicts with the object's state (e.g. stepping a running scene).
    #[error("failed precondition: {0}")]
    FailedPrecondition(String),
    /// The server is shutting down or the scene is being rebuilt: retry later.
    #[error("unavailable: {0}")]
    Unavailable(String),
    /// The store cannot take writes (its database is read-only, or a commit failed), or
    /// cannot be opened (missing, empty or damaged): nothing was stored. To fix: the
    /// operator makes the data directory writable or restores the database from a backup.
    #[error("store unavailable: {0}")]
    StoreUnavailable(String),
    /// The store failed (disk full, database locked): nothing was acknowledged.
    #[error("internal: {0}")]
    Internal(String),
    /// The configuration is invalid: fix the file, variable or flag named (exit code 64).
    #[error("configuration: {0}")]
    Config(String),
}

impl ServiceError {
    /// The message alone, without the variant's prefix (what a damaged scene's reason
    /// quotes).
    pub fn detail(&self) -> &str {
        match self {
            ServiceError::InvalidArgument(m)
            | ServiceError::Unauthenticated(m)
            | ServiceError::PermissionDenied(m)
            | ServiceError::NotFound(m)
            | ServiceError::TooLarge(m)
            | ServiceError::RateLimited(m)
            | ServiceError::QuotaExceeded(m)
            | ServiceError::FailedPrecondition(m)
            | ServiceError::Unavailable(m)
            | ServiceError::StoreUnavailable(m)
            | ServiceError::Internal(m)
            | ServiceError::Config(m) => m,
        }
    }

    /// The canonical gRPC status code name (also the JSON error's `status`).
    pub fn status_name(&self) -> &'static str {
        match self {
            ServiceError::InvalidArgument(_) => "INVALID_ARGUMENT",
            ServiceError::Unauthenticated(_) => "UNAUTHENTICATED",
            ServiceError::PermissionDenied(_) => "PERMISSION_DENIED",
            ServiceError::NotFound(_) => "NOT_FOUND",
            ServiceError::TooLarge(_) => "OUT_OF_RANGE",
            ServiceError::RateLimited(_) | ServiceError::QuotaExceeded(_) => "RESOURCE_EXHAUSTED",
            ServiceError::FailedPrecondition(_) => "FAILED_PRECONDITION",
            ServiceError::Unavailable(_) | ServiceError::StoreUnavailable(_) => "UNAVAILABLE",
            ServiceError::Internal(_) | ServiceError::Config(_) => "INTERNAL",
        }
    }

    /// The HTTP status of the JSON API.
    pub fn http_status(&self) -> u16 {
        match self {
            ServiceError::InvalidArgument(_) => 400,
            ServiceError::Unauthenticated(_) => 401,
            ServiceError::PermissionDenied(_) => 403,
            ServiceError::NotFound(_) => 404,
            ServiceError::FailedPrecondition(_) => 409,
            ServiceError::TooLarge(_) => 413,
            ServiceError::RateLimited(_) | ServiceError::QuotaExceeded(_) => 429,
            ServiceError::Unavailable(_) | ServiceError::StoreUnavailable(_) => 503,
            ServiceError::Internal(_) | ServiceError::Config(_) => 500,
        }
    }

    /// The gRPC status.
    pub fn to_status(&self) -> tonic::Status {
        use tonic::Code;
        let code = match self {
            ServiceError::InvalidArgument(_) => Code::InvalidArgument,
            ServiceError::Unauthenticated(_) => Code::Unauthenticated,
            ServiceError::PermissionDenied(_) => Code::PermissionDenied,
            ServiceError::NotFound(_) => Code::NotFound,
            ServiceError::TooLarge(_) => Code::OutOfRange,
            ServiceError::RateLimited(_) | ServiceError::QuotaExceeded(_) => {
                Code::ResourceExhausted
            }
            ServiceError::FailedPrecondition(_) => Code::FailedPrecondition,
            ServiceError::Unavailable(_) | ServiceError::StoreUnavailable(_) => Code::Unavailable,
            ServiceError::Internal(_) | ServiceError::Config(_) => Code::Internal,
        };
        tonic::Status::new(code, self.to_string())
    }

    /// The WebSocket close code (also a gRPC stream's `Close.code`) of a refused
    /// subscription.
    pub fn close_code(&self) -> u32 {
        use crate::scene::close_code as cc;
        match self {
            ServiceError::QuotaExceeded(_) => cc::QUOTA,
            ServiceError::NotFound(_) => cc::SCENE_GONE,
            ServiceError::PermissionDenied(_) | ServiceError::Unauthenticated(_) => {
                cc::UNAUTHORIZED
            }
            ServiceError::Unavailable(_) => cc::GOING_AWAY,
            _ => cc::BAD_REQUEST,
        }
    }

    /// The JSON error body: `{"error": {"code": 404, "status": "NOT_FOUND", "message": …}}`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "error": {
                "code": self.http_status(),
                "status": self.status_name(),
                "message": self.to_string(),
            }
        })
    }
}

impl From<ServiceError> for tonic::Status {
    fn from(e: ServiceError) -> Self {
        e.to_status()
    }
}

impl From<rigstream_api::ApiError> for ServiceError {
    /// A request the api crate refuses: its message as it is, an oversized message as
    /// [`ServiceError::TooLarge`] and everything else as [`ServiceError::InvalidArgument`].
    fn from(e: rigstream_api::ApiError) -> Self {
        match e {
            rigstream_api::ApiError::TooLarge { .. } => ServiceError::TooLarge(e.to_string()),
            rigstream_api::ApiError::InvalidField(m) => ServiceError::InvalidArgument(m),
            e => ServiceError::InvalidArgument(e.to_string()),
        }
    }
}

impl From<rigstream_store::StoreError> for ServiceError {
    /// The store's refusals as the service's: a store that takes no writes or cannot be
    /// reached (and a lost lease) are unavailable, a failed query or file is internal.
    fn from(e: rigstream_store::StoreError) -> Self {
        use rigstream_store::StoreError as E;
        match e {
            E::Unavailable(m) => ServiceError::StoreUnavailable(m),
            e @ E::Fenced { .. } => ServiceError::Unavailable(e.to_string()),
            e @ (E::Query(_) | E::Io(_)) => ServiceError::Internal(e.to_string()),
        }
    }
}

/// A shorter name inside the crate.
pub type Result<T, E = ServiceError> = std::result::Result<T, E>;
