//! A call's answer on the bus, and the service's errors carried across it with their kind,
//! so an edge answers the client with the status and close code the owner chose.

use rigstream_service::ServiceError;

use crate::wire::{Failure, Reply};

/// The failure kind of "this process no longer runs the scene; nothing was applied": the
/// edge sends the call again, to whichever process takes the scene.
pub const MOVED: &str = "Moved";

/// Whether an answer says the scene moved (see [`MOVED`]).
pub fn moved(r: &Reply) -> bool {
    r.error.as_ref().is_some_and(|f| f.kind == MOVED)
}

/// An answer to send back.
pub fn reply(result: Result<Vec<u8>, ServiceError>) -> Reply {
    match result {
        Ok(ok) => Reply { ok, error: None },
        Err(e) => Reply {
            ok: Vec::new(),
            error: Some(failure(&e)),
        },
    }
}

fn failure(e: &ServiceError) -> Failure {
    let kind = match e {
        ServiceError::InvalidArgument(_) => "InvalidArgument",
        ServiceError::Unauthenticated(_) => "Unauthenticated",
        ServiceError::PermissionDenied(_) => "PermissionDenied",
        ServiceError::NotFound(_) => "NotFound",
        ServiceError::TooLarge(_) => "TooLarge",
        ServiceError::RateLimited(_) => "RateLimited",
        ServiceError::QuotaExceeded(_) => "QuotaExceeded",
        ServiceError::FailedPrecondition(_) => "FailedPrecondition",
        ServiceError::Unavailable(_) => "Unavailable",
        ServiceError::StoreUnavailable(_) => "StoreUnavailable",
        ServiceError::Config(_) | ServiceError::Internal(_) => "Internal",
    };
    Failure {
        kind: kind.into(),
        message: e.detail().to_owned(),
    }
}

/// The answer as the service's result.
pub fn outcome(r: Reply) -> Result<Vec<u8>, ServiceError> {
    let Some(f) = r.error else {
        return Ok(r.ok);
    };
    let m = f.message;
    Err(match f.kind.as_str() {
        "InvalidArgument" => ServiceError::InvalidArgument(m),
        "Unauthenticated" => ServiceError::Unauthenticated(m),
        "PermissionDenied" => ServiceError::PermissionDenied(m),
        "NotFound" => ServiceError::NotFound(m),
        "TooLarge" => ServiceError::TooLarge(m),
        "RateLimited" => ServiceError::RateLimited(m),
        "QuotaExceeded" => ServiceError::QuotaExceeded(m),
        "FailedPrecondition" => ServiceError::FailedPrecondition(m),
        "Unavailable" => ServiceError::Unavailable(m),
        "StoreUnavailable" => ServiceError::StoreUnavailable(m),
        _ => ServiceError::Internal(m),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_refusal_crosses_the_bus_as_itself() {
        for e in [
            ServiceError::InvalidArgument("a".into()),
            ServiceError::NotFound("b".into()),
            ServiceError::QuotaExceeded("c".into()),
            ServiceError::FailedPrecondition("d".into()),
            ServiceError::Unavailable("e".into()),
            ServiceError::StoreUnavailable("f".into()),
            ServiceError::Internal("g".into()),
        ] {
            let before = format!("{e:?}");
            let after = outcome(reply(Err(e))).unwrap_err();
            assert_eq!(format!("{after:?}"), before);
        }
        assert_eq!(outcome(reply(Ok(vec![1, 2]))).unwrap(), vec![1, 2]);
    }
}
