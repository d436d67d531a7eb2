//! The durable store ([`rigstream_store`]) as the service uses it, and the service's
//! helpers for ids, hashes and private files.

use std::path::Path;

use sha2::{Digest, Sha256};

use crate::error::{Result, ServiceError};

pub use rigstream_store::{
    AssetRow, IntegrityCheck, JournalRow, Lease, PUBLIC_TENANT, SceneRow, Snapshot, Store,
    StoredScene, TokenRow, now_unix,
};

/// Lower-case hex.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `bytes`, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// `n` random bytes from the operating system.
///
/// # Errors
/// [`ServiceError::Internal`] when the OS has no randomness.
pub fn random_bytes(n: usize) -> Result<Vec<u8>> {
    let mut b = vec![0u8; n];
    getrandom::fill(&mut b).map_err(|e| ServiceError::Internal(format!("randomness: {e}")))?;
    Ok(b)
}

/// Writes `text` to `path` readable by the owner only.
///
/// # Errors
/// [`ServiceError::Internal`].
pub fn write_private(path: &Path, text: &str) -> Result<()> {
    write_private_with(path, text, false)
}

/// [`write_private`] for a file that must not exist yet (the admin token, never
/// overwritten).
///
/// # Errors
/// [`ServiceError::Internal`], also when the file exists.
pub fn write_new_private(path: &Path, text: &str) -> Result<()> {
    write_private_with(path, text, true)
}

fn write_private_with(path: &Path, text: &str, new: bool) -> Result<()> {
    use std::io::Write;
    let mut o = std::fs::OpenOptions::new();
    if new {
        o.write(true).create_new(true);
    } else {
        o.write(true).create(true).truncate(true);
    }
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
    o.open(path)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .map_err(|e| ServiceError::Internal(format!("cannot write {}: {e}", path.display())))
}
