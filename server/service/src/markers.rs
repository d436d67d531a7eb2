//! Markers with notes on a take's timeline, stored with the take (by tenant and the take's
//! asset hash) in the scene store, so they survive a restart; listed, added and deleted
//! through the JSON API, and announced to the take's review room.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::app::{App, blocking};
use crate::auth::{Principal, Scope};
use crate::error::{Result, ServiceError};
use crate::store::Store;

/// The most markers one take may hold per tenant.
pub const MAX_MARKERS: usize = 500;
/// The longest note, bytes.
pub const MAX_NOTE_BYTES: usize = 500;

/// One marker.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct Marker {
    /// Its id.
    pub id: i64,
    /// Where on the take's timeline, seconds.
    pub t_s: f64,
    /// The note.
    pub note: String,
    /// The id of the token that wrote it.
    pub author: String,
    /// When, Unix seconds.
    pub created_unix: i64,
}

/// The body of `POST /v1/assets/{hash}/markers`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "camelCase")]
pub struct NewMarker {
    /// Seconds into the take (0..=86400).
    pub t_s: f64,
    /// The note (at most [`MAX_NOTE_BYTES`]).
    #[serde(default)]
    pub note: String,
}

impl From<rigstream_store::Marker> for Marker {
    fn from(m: rigstream_store::Marker) -> Self {
        Marker {
            id: m.id,
            t_s: m.t_s,
            note: m.note,
            author: m.author,
            created_unix: m.created_unix,
        }
    }
}

/// A take's markers as the API shows them.
fn listed(store: &Store, tenant: &str, hash: &str) -> Result<Vec<Marker>> {
    Ok(store
        .markers(tenant, hash)?
        .into_iter()
        .map(Marker::from)
        .collect())
}

impl App {
    /// A take's markers (view scope; the take must be an asset the tenant may use).
    ///
    /// # Errors
    /// Scope, not found.
    pub async fn list_markers(self: &Arc<Self>, p: &Principal, hash: &str) -> Result<Vec<Marker>> {
        p.require(Scope::View)?;
        let (app, tenant, hash) = (self.clone(), p.tenant_id.clone(), hash.to_owned());
        blocking(move || {
            app.library.get(&tenant, &hash)?;
            listed(&app.store, &tenant, &hash)
        })
        .await
    }

    /// A take's markers without a scope check (for the review room, whose members were
    /// checked when they joined).
    ///
    /// # Errors
    /// Store errors.
    pub async fn list_markers_unchecked(
        self: &Arc<Self>,
        tenant: &str,
        hash: &str,
    ) -> Result<Vec<Marker>> {
        let (app, tenant, hash) = (self.clone(), tenant.to_owned(), hash.to_owned());
        blocking(move || listed(&app.store, &tenant, &hash)).await
    }

    /// Adds a marker (control scope) and tells the take's review room.
    ///
    /// # Errors
    /// Scope; a time or note out of range; the take's [`MAX_MARKERS`] (failed precondition);
    /// not found.
    pub async fn add_marker(
        self: &Arc<Self>,
        p: &Principal,
        hash: &str,
        m: NewMarker,
    ) -> Result<Marker> {
        self.gate(p, Scope::Control)?;
        if !(m.t_s.is_finite() && (0.0..=86_400.0).contains(&m.t_s)) {
            return Err(ServiceError::InvalidArgument(format!(
                "tS = {}: it must be 0..=86400 seconds",
                m.t_s
            )));
        }
        if m.note.len() > MAX_NOTE_BYTES {
            return Err(ServiceError::InvalidArgument(format!(
                "note: {} bytes; at most {MAX_NOTE_BYTES}",
                m.note.len()
            )));
        }
        let (app, tenant, take, author) = (
            self.clone(),
            p.tenant_id.clone(),
            hash.to_owned(),
            p.token_id.clone(),
        );
        let marker = blocking(move || {
            app.library.get(&tenant, &take)?;
            app.store
                .add_marker(&tenant, &take, m.t_s, &m.note, &author, MAX_MARKERS)?
                .map(Marker::from)
                .ok_or_else(|| {
                    ServiceError::FailedPrecondition(format!(
                        "the take has {MAX_MARKERS} markers; delete some first"
                    ))
                })
        })
        .await?;
        self.reviews
            .announce(&p.tenant_id, hash, &serde_json::json!({ "marker": marker }));
        Ok(marker)
    }

    /// Deletes a marker (control scope) and tells the take's review room.
    ///
    /// # Errors
    /// Scope, not found.
    pub async fn delete_marker(self: &Arc<Self>, p: &Principal, hash: &str, id: i64) -> Result<()> {
        self.gate(p, Scope::Control)?;
        let (app, tenant, h) = (self.clone(), p.tenant_id.clone(), hash.to_owned());
        let gone = blocking(move || Ok(app.store.delete_marker(&tenant, &h, id)?)).await?;
        if !gone {
            return Err(ServiceError::NotFound(format!(
                "marker {id} of take {hash}"
            )));
        }
        self.reviews.announce(
            &p.tenant_id,
            hash,
            &serde_json::json!({ "markerDeleted": id }),
        );
        Ok(())
    }
}
