//! The asset library: uploads validated by importing them (off the async threads), stored
//! by content hash, imported once and shared; scenario files and spawns resolve assets by
//! hash or by name within a tenant (its own first, then the bundled public ones).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use rigstream_assets::{Asset, Limits, import_bytes};
use rigstream_proto::v1 as pb;

use crate::convert::skeleton_description;
use crate::error::{Result, ServiceError};
use crate::store::{AssetRow, PUBLIC_TENANT, Store, sha256_hex};

/// An imported asset with what clients need to know of it.
#[derive(Debug)]
pub struct Imported {
    /// Its metadata.
    pub row: AssetRow,
    /// The import.
    pub asset: Arc<Asset>,
    /// Skeleton, skins and morph sets for clients.
    pub description: pb::SkeletonDescription,
}

impl Imported {
    /// The wire description of the asset.
    pub fn info(&self) -> pb::AssetInfo {
        pb::AssetInfo {
            hash: self.row.hash.clone(),
            name: self.row.name.clone(),
            format: self.row.format.clone(),
            size_bytes: self.row.size_bytes,
            clips: self.asset.clips.iter().map(|c| c.name.clone()).collect(),
            skeleton: Some(self.description.clone()),
        }
    }
}

/// The library.
#[derive(Debug)]
pub struct AssetLibrary {
    store: Arc<Store>,
    cache: Mutex<HashMap<String, Arc<Imported>>>,
    limits: Limits,
}

fn format_of(name: &str, bytes: &[u8]) -> &'static str {
    if bytes.starts_with(b"glTF") {
        "glb"
    } else if name.to_ascii_lowercase().ends_with(".bvh")
        || bytes
            .iter()
            .position(|b| !b.is_ascii_whitespace())
            .is_some_and(|i| bytes[i..].starts_with(b"HIERARCHY"))
    {
        "bvh"
    } else {
        "gltf"
    }
}

/// The cache's key of an import: the bytes' hash and the unit scale they were imported at
/// (one BVH file stored by two tenants at two scales is two skeletons).
fn cache_key(row: &AssetRow) -> String {
    format!("{}@{:08x}", row.hash, row.unit_scale.to_bits())
}

fn is_hash(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
}

impl AssetLibrary {
    /// A library over the store's assets.
    pub fn new(store: Arc<Store>) -> Self {
        Self {
            store,
            cache: Mutex::new(HashMap::new()),
            limits: Limits::default(),
        }
    }

    fn import_row(&self, row: AssetRow) -> Result<Arc<Imported>> {
        if let Some(hit) = self
            .cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .get(&cache_key(&row))
        {
            return Ok(Arc::new(Imported {
                row,
                asset: hit.asset.clone(),
                description: hit.description.clone(),
            }));
        }
        let bytes = self.store.asset_bytes(&row.hash).map_err(|e| {
            ServiceError::Internal(format!("asset {} is missing from the store: {e}", row.hash))
        })?;
        let asset = import_bytes(&row.name, &bytes, row.unit_scale, &self.limits)
            .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
        Ok(self.remember(row, asset))
    }

    /// Caches an import under its hash (the first import of a hash stays).
    fn remember(&self, row: AssetRow, asset: Asset) -> Arc<Imported> {
        let description = skeleton_description(&row.hash, &asset);
        let imported = Arc::new(Imported {
            row,
            asset: Arc::new(asset),
            description,
        });
        self.cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .entry(cache_key(&imported.row))
            .or_insert_with(|| imported.clone());
        imported
    }

    /// The tenant's (or the public) row of an asset.
    fn row(&self, tenant: &str, hash: &str) -> Result<AssetRow> {
        self.store
            .assets_for(tenant)?
            .into_iter()
            .find(|r| r.hash == hash)
            .ok_or_else(|| {
                ServiceError::NotFound(format!(
                    "no asset {hash} for this tenant; GET /v1/assets lists them"
                ))
            })
    }

    /// An asset by hash, if the tenant may use it.
    ///
    /// # Errors
    /// [`ServiceError::NotFound`].
    pub fn get(&self, tenant: &str, hash: &str) -> Result<Arc<Imported>> {
        self.import_row(self.row(tenant, hash)?)
    }

    /// Resolves a scenario's `file`: a hash, or a name (a path counts by its file name) that
    /// means the tenant's first asset of that name, else the first public one — so later
    /// uploads under the same name never change what an existing scene replays.
    ///
    /// # Errors
    /// A message for the scenario error.
    pub fn resolve(&self, tenant: &str, file: &str) -> std::result::Result<Arc<Imported>, String> {
        let rows = self.store.assets_for(tenant).map_err(|e| e.to_string())?;
        // A path as a scenario on disk writes it (`../../assets/Fox.glb`) names the stored
        // asset by its file name, so the same file drives the CLI and a live scene.
        let name = file.rsplit(['/', '\\']).next().unwrap_or(file);
        let row = if is_hash(name) {
            rows.into_iter().find(|r| r.hash == name)
        } else {
            let named: Vec<AssetRow> = rows.into_iter().filter(|r| r.name == name).collect();
            let own = named.iter().rev().find(|r| r.tenant_id == tenant);
            let public = named.iter().rev().find(|r| r.tenant_id == PUBLIC_TENANT);
            if let (Some(o), Some(p)) = (own, public)
                && o.hash != p.hash
            {
                // The CLI reading the repository's bundled file would get other bytes.
                tracing::warn!(tenant = %tenant, file = %file, own = %o.hash, bundled = %p.hash, "a scenario file name resolves to the tenant's upload, not the bundled asset of that name");
            }
            own.or(public).cloned()
        };
        let row = row.ok_or_else(|| {
            let from = if name == file {
                String::new()
            } else {
                format!(" (the file name of `{file}`)")
            };
            format!(
                "no asset `{name}`{from} in the store; upload it (POST /v1/assets) or use a hash"
            )
        })?;
        self.import_row(row).map_err(|e| e.to_string())
    }

    /// Every asset the tenant may use.
    ///
    /// # Errors
    /// Store errors.
    pub fn list(&self, tenant: &str) -> Result<Vec<Arc<Imported>>> {
        self.store
            .assets_for(tenant)?
            .into_iter()
            .map(|r| self.import_row(r))
            .collect()
    }

    /// Validates (imports) and stores an upload. Blocking: call it off the async threads.
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] with the importer's message,
    /// [`ServiceError::TooLarge`], [`ServiceError::QuotaExceeded`].
    pub fn upload(
        &self,
        tenant: &str,
        name: &str,
        bytes: &[u8],
        unit_scale: f32,
        max_bytes: usize,
        quota_bytes: u64,
    ) -> Result<Arc<Imported>> {
        if bytes.len() > max_bytes {
            return Err(ServiceError::TooLarge(format!(
                "the asset is {} bytes; the limit is {max_bytes}",
                bytes.len()
            )));
        }
        if name.is_empty() || name.len() > 256 || name.contains(['/', '\\', '\0']) {
            return Err(ServiceError::InvalidArgument(
                "name must be 1..=256 bytes without slashes (e.g. Fox.glb)".into(),
            ));
        }
        if !(unit_scale.is_finite() && unit_scale >= 0.0) {
            return Err(ServiceError::InvalidArgument(format!(
                "unit_scale must be a number ≥ 0 (0: the default), got {unit_scale}"
            )));
        }
        let used = self.store.tenant_asset_bytes(tenant)?;
        if used + bytes.len() as u64 > quota_bytes {
            return Err(ServiceError::QuotaExceeded(format!(
                "the tenant stores {used} asset bytes; {} more would pass its {quota_bytes}-byte quota",
                bytes.len()
            )));
        }
        let scale = if unit_scale == 0.0 { 1.0 } else { unit_scale };
        let hash = sha256_hex(bytes);
        // The row a scene resolves the hash to: the tenant's own, else the public one.
        let visible = self.store.assets_for(tenant)?;
        let resolved = visible
            .iter()
            .find(|r| r.hash == hash && r.tenant_id == tenant)
            .or_else(|| visible.iter().find(|r| r.hash == hash));
        if let Some(old) = resolved.filter(|r| r.unit_scale != scale) {
            // Scenes name assets by hash, and the tenant's own row would shadow a public
            // one: another scale under one hash would change what they replay.
            let whose = if old.tenant_id == tenant {
                "this tenant's"
            } else {
                "a bundled"
            };
            return Err(ServiceError::InvalidArgument(format!(
                "these bytes are {whose} asset {hash} ({}) with unit_scale {}; scenes replay \
                 it at that scale, so it cannot change (upload it with unit_scale {})",
                old.name, old.unit_scale, old.unit_scale
            )));
        }
        let asset = import_bytes(name, bytes, scale, &self.limits)
            .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
        let row = AssetRow {
            tenant_id: tenant.to_owned(),
            hash,
            name: name.to_owned(),
            format: format_of(name, bytes).to_owned(),
            size_bytes: bytes.len() as u64,
            unit_scale: scale,
        };
        self.store.put_asset(&row, bytes)?;
        Ok(self.remember(row, asset))
    }

    /// The stored bytes of an asset the tenant may use.
    ///
    /// # Errors
    /// [`ServiceError::NotFound`].
    pub fn bytes(&self, tenant: &str, hash: &str) -> Result<(AssetRow, Vec<u8>)> {
        let row = self.row(tenant, hash)?;
        let bytes = self
            .store
            .asset_bytes(hash)
            .map_err(|e| ServiceError::Internal(format!("asset {hash}: {e}")))?;
        Ok((row, bytes))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One BVH file stored by two tenants at two unit scales: each tenant's import has its
    /// own scale, whichever was imported first, and a tenant cannot change its own.
    #[test]
    fn one_file_at_two_scales_is_two_imports() {
        let dir = std::env::temp_dir().join(format!(
            "rigstream-library-test-{}-{:x}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let store = Arc::new(Store::open(&dir).unwrap());
        store.create_tenant("a", "a").unwrap();
        store.create_tenant("b", "b").unwrap();
        let bvh = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/cmu_02_01_walk.bvh"
        ))
        .unwrap();
        let lib = AssetLibrary::new(store.clone());
        let a = lib
            .upload("a", "w.bvh", &bvh, 0.05, usize::MAX, u64::MAX)
            .unwrap();
        let b = lib
            .upload("b", "w.bvh", &bvh, 1.0, usize::MAX, u64::MAX)
            .unwrap();
        assert_eq!(a.row.hash, b.row.hash);
        let leg = |i: &Imported| {
            let rest = i.asset.skeleton.rest_pose();
            rest.iter()
                .map(|t| t.translation.length())
                .fold(0.0f32, f32::max)
        };
        let (la, lb) = (
            leg(&lib.get("a", &a.row.hash).unwrap()),
            leg(&lib.get("b", &b.row.hash).unwrap()),
        );
        assert!((lb / la - 20.0).abs() < 1e-3, "{la} {lb}");
        // A fresh library (a restart) imports each at its own scale again.
        let fresh = AssetLibrary::new(store.clone());
        assert_eq!(leg(&fresh.get("b", &b.row.hash).unwrap()), lb);
        assert_eq!(leg(&fresh.get("a", &a.row.hash).unwrap()), la);
        let e = lib
            .upload("a", "w.bvh", &bvh, 2.0, usize::MAX, u64::MAX)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unit_scale 0.05"), "{e}");
        lib.upload("a", "w.bvh", &bvh, 0.05, usize::MAX, u64::MAX)
            .unwrap();
        // A public copy at one scale: a tenant's upload at another would shadow it.
        let glb =
            std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/Fox.glb")).unwrap();
        let _ = store.create_tenant(PUBLIC_TENANT, "public");
        lib.upload(PUBLIC_TENANT, "Fox.glb", &glb, 1.0, usize::MAX, u64::MAX)
            .unwrap();
        let e = lib
            .upload("b", "f.glb", &glb, 0.5, usize::MAX, u64::MAX)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a bundled asset") && e.contains("Fox.glb"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
