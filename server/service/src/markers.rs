//! Markers with notes on a take's timeline, stored with the take (by tenant and the take's
//! asset hash) in the scene store, so they survive a restart; listed, added and deleted
//! through the JSON API, and announced to the take's review room.

use std::sync::Arc;

use rusqlite::params;
use serde::{Deserialize, Serialize};

use crate::app::{App, blocking};
use crate::auth::{Principal, Scope};
use crate::error::{Result, ServiceError};
use crate::store::{Store, now_unix};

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

impl Store {
    /// The markers of a take, by time.
    ///
    /// # Errors
    /// Store errors.
    pub fn markers(&self, tenant: &str, hash: &str) -> Result<Vec<Marker>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT id, t_s, note, author, created_unix FROM take_markers
             WHERE tenant_id = ?1 AND asset_hash = ?2 ORDER BY t_s, id",
        )?;
        let rows = st.query_map(params![tenant, hash], |r| {
            Ok(Marker {
                id: r.get(0)?,
                t_s: r.get(1)?,
                note: r.get(2)?,
                author: r.get(3)?,
                created_unix: r.get(4)?,
            })
        })?;
        Ok(rows.collect::<std::result::Result<Vec<_>, _>>()?)
    }

    /// Stores a marker.
    ///
    /// # Errors
    /// The store cannot take writes; store errors.
    pub fn add_marker(
        &self,
        tenant: &str,
        hash: &str,
        t_s: f64,
        note: &str,
        author: &str,
    ) -> Result<Marker> {
        self.check_writable()?;
        let created_unix = now_unix();
        // Counted and inserted under one hold of the connection: concurrent adds cannot
        // pass the cap together.
        let db = self.db();
        let n: i64 = db.query_row(
            "SELECT COUNT(*) FROM take_markers WHERE tenant_id = ?1 AND asset_hash = ?2",
            params![tenant, hash],
            |r| r.get(0),
        )?;
        if n as usize >= MAX_MARKERS {
            return Err(ServiceError::FailedPrecondition(format!(
                "the take has {MAX_MARKERS} markers; delete some first"
            )));
        }
        db.execute(
            "INSERT INTO take_markers(tenant_id, asset_hash, t_s, note, author, created_unix) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![tenant, hash, t_s, note, author, created_unix],
        )?;
        Ok(Marker {
            id: db.last_insert_rowid(),
            t_s,
            note: note.to_owned(),
            author: author.to_owned(),
            created_unix,
        })
    }

    /// Deletes a marker; whether there was one.
    ///
    /// # Errors
    /// The store cannot take writes; store errors.
    pub fn delete_marker(&self, tenant: &str, hash: &str, id: i64) -> Result<bool> {
        self.check_writable()?;
        let n = self.db().execute(
            "DELETE FROM take_markers WHERE tenant_id = ?1 AND asset_hash = ?2 AND id = ?3",
            params![tenant, hash, id],
        )?;
        Ok(n > 0)
    }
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
            app.store.markers(&tenant, &hash)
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
        blocking(move || app.store.markers(&tenant, &hash)).await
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
                .add_marker(&tenant, &take, m.t_s, &m.note, &author)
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
        let gone = blocking(move || app.store.delete_marker(&tenant, &h, id)).await?;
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
