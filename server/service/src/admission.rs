//! Admission of uploads: one budget of bytes being received and imported at once, over every
//! tenant and both transports (`limits.upload_bytes_in_flight`), so that a flood of large
//! uploads costs at most that much memory; an upload past it is refused at once (503 with
//! `Retry-After`, gRPC UNAVAILABLE). When a large upload's place is given back, the
//! allocator is asked to return its free pages: glibc keeps freed arenas resident
//! otherwise, and RSS would stay at the flood's peak.

use std::sync::Arc;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::error::{Result, ServiceError};

/// The budget counts KiB, so that a `u32` of permits covers any configured size.
const UNIT: u64 = 1024;

/// Uploads at or over this size give the allocator's free pages back when they end.
const TRIM_AFTER_BYTES: u64 = 1 << 20;

/// The bytes-in-flight budget.
#[derive(Debug)]
pub struct UploadBudget {
    units: Arc<Semaphore>,
    bytes: u64,
}

/// One upload's place in the budget, given back on drop.
#[derive(Debug)]
pub struct UploadPermit {
    _units: OwnedSemaphorePermit,
    bytes: u64,
}

impl UploadBudget {
    /// A budget of `bytes`.
    pub fn new(bytes: u64) -> UploadBudget {
        let units = usize::try_from(bytes.div_ceil(UNIT))
            .unwrap_or(usize::MAX)
            .min(u32::MAX as usize)
            .min(Semaphore::MAX_PERMITS);
        UploadBudget {
            units: Arc::new(Semaphore::new(units)),
            bytes,
        }
    }

    /// Admits an upload of `bytes`, or refuses it while the budget is taken.
    ///
    /// # Errors
    /// [`ServiceError::Unavailable`] saying to retry.
    pub fn try_admit(&self, bytes: u64) -> Result<UploadPermit> {
        let units = u32::try_from(bytes.div_ceil(UNIT).max(1)).unwrap_or(u32::MAX);
        let permit = self
            .units
            .clone()
            .try_acquire_many_owned(units)
            .map_err(|_| {
                ServiceError::Unavailable(format!(
                    "uploads being received use the server's {}-byte budget \
                 (limits.upload_bytes_in_flight); retry in a second",
                    self.bytes
                ))
            })?;
        Ok(UploadPermit {
            _units: permit,
            bytes,
        })
    }
}

impl Drop for UploadPermit {
    fn drop(&mut self) {
        if self.bytes >= TRIM_AFTER_BYTES {
            match tokio::runtime::Handle::try_current() {
                Ok(h) => drop(h.spawn_blocking(give_back_free_memory)),
                Err(_) => give_back_free_memory(),
            }
        }
    }
}

/// Returns the allocator's free pages to the system (glibc `malloc_trim`; elsewhere the
/// allocator does it itself).
pub fn give_back_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[allow(
        unsafe_code,
        reason = "malloc_trim is glibc's C call; it takes a plain integer and touches only \
                  the allocator's own state"
    )]
    // SAFETY: malloc_trim(0) is thread-safe (it takes each arena's lock) and has no
    // pointer arguments.
    unsafe {
        libc::malloc_trim(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uploads_past_the_budget_are_refused_until_one_ends() {
        let b = UploadBudget::new(10 << 20);
        let first = b.try_admit(6 << 20).unwrap();
        let e = b.try_admit(6 << 20).unwrap_err();
        assert!(matches!(e, ServiceError::Unavailable(_)), "{e}");
        let _small = b.try_admit(1 << 20).unwrap();
        drop(first);
        b.try_admit(6 << 20).unwrap();
    }
}
