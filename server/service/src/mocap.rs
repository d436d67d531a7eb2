//! `POST /v1/mocap/bake`: a take (an asset's clip), optionally retargeted onto a humanoid
//! asset, through a filter stack, baked into a new BVH asset. The result is stored like an
//! upload, by the hash of its bytes, so a recipe baked again gives the same asset, and a
//! scene that plays a baked asset replays the same motion whatever later versions of the
//! retarget or the filters would bake (the bytes are what the scene stored).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use rigstream_assets::{Asset, BvhExport, GlbAnimationExport, export_bvh, export_glb_animation};
use rigstream_mocap::{FilterStack, Mode, Take, retarget};
use serde::Deserialize;
use serde_json::{Value, json};

use crate::app::{App, blocking};
use crate::auth::Principal;
use crate::auth::Scope;
use crate::error::{Result, ServiceError};

/// `asset`'s clip (by name or index; the first when `None`) sampled at `rate` Hz, and its name.
fn sampled(
    asset: &rigstream_assets::Asset,
    clip: Option<&str>,
    rate: f32,
) -> Result<(Take, String)> {
    let found = match clip {
        None => asset.clips.first(),
        Some(c) => asset.find_clip(c).map(|i| &asset.clips[i]),
    };
    let clip = found.ok_or_else(|| {
        ServiceError::InvalidArgument(format!(
            "clip: `{}` has no clip {}",
            asset.name,
            clip.unwrap_or("0")
        ))
    })?;
    let take = Take::from_clip(&asset.skeleton, clip, rate)
        .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
    Ok((take, clip.name.clone()))
}

/// Bakes run at once across the process (each takes a core for up to seconds); more are
/// refused with a retry hint rather than queued behind the scenes' threads.
const MAX_BAKES_AT_ONCE: usize = 2;
static BAKES: AtomicUsize = AtomicUsize::new(0);

/// A place among the running bakes, given back on drop.
struct BakeSlot;

impl BakeSlot {
    fn take() -> Result<Self> {
        if BAKES.fetch_add(1, Ordering::AcqRel) >= MAX_BAKES_AT_ONCE {
            BAKES.fetch_sub(1, Ordering::AcqRel);
            return Err(ServiceError::RateLimited(format!(
                "{MAX_BAKES_AT_ONCE} bakes are running; retry in a few seconds"
            )));
        }
        Ok(Self)
    }
}

impl Drop for BakeSlot {
    fn drop(&mut self) {
        BAKES.fetch_sub(1, Ordering::AcqRel);
    }
}

/// The most entries a bone map may hold (there are 21 humanoid bones).
const MAX_BONE_MAP: usize = 64;

/// The body of `POST /v1/mocap/bake`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "camelCase")]
pub struct BakeRequest {
    /// The take: an asset's content hash.
    pub take: String,
    /// Its clip, by name or index (default the first).
    #[serde(default)]
    pub clip: Option<String>,
    /// Frames a second the take is sampled at (default 60).
    #[serde(default)]
    pub rate_hz: Option<f32>,
    /// Retarget onto this humanoid asset (content hash) first.
    #[serde(default)]
    pub onto: Option<String>,
    /// The target's bone map: humanoid bone → joint name.
    #[serde(default)]
    pub bone_map: BTreeMap<String, String>,
    /// The take's bone map.
    #[serde(default)]
    pub source_bone_map: BTreeMap<String, String>,
    /// The filters (docs/mocap.md), applied offline.
    #[serde(default)]
    pub stack: FilterStack,
    /// `bvh` (the default): the take alone; `glb`: the target's (or the take's own) GLB
    /// with the take as one more animation, `baked`, meshes and all.
    #[serde(default)]
    pub format: Option<String>,
}

impl App {
    /// Bakes a take: retarget, filters, BVH, stored as an asset of the caller's tenant.
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] naming the field or filter parameter at fault (an
    /// unmappable skeleton lists the bones it lacks); not found for an unknown asset; the
    /// upload's size and quota errors.
    pub async fn bake_mocap(self: &Arc<Self>, p: &Principal, req: BakeRequest) -> Result<Value> {
        self.gate(p, Scope::Control)?;
        for (what, map) in [
            ("boneMap", &req.bone_map),
            ("sourceBoneMap", &req.source_bone_map),
        ] {
            if map.len() > MAX_BONE_MAP || map.iter().any(|(k, v)| k.len() > 256 || v.len() > 256) {
                return Err(ServiceError::InvalidArgument(format!(
                    "{what}: at most {MAX_BONE_MAP} entries of at most 256 bytes"
                )));
            }
        }
        if req.stack.filters.len() > rigstream_mocap::stack::MAX_FILTERS {
            return Err(ServiceError::InvalidArgument(format!(
                "stack.filters: at most {} filters",
                rigstream_mocap::stack::MAX_FILTERS
            )));
        }
        let slot = BakeSlot::take()?;
        let (app, tenant) = (self.clone(), p.tenant_id.clone());
        blocking(move || {
            let _slot = slot;
            app.bake_blocking(&tenant, &req)
        })
        .await
    }

    /// The take as a file: BVH of its frames, or `owner`'s GLB (fetched by hash) with it
    /// as one more animation; the extension and the unit scale to store it at.
    fn file_of(
        &self,
        tenant: &str,
        owner: &(String, Arc<Asset>, f32),
        clean: &Take,
        glb: bool,
        frame_time: f64,
    ) -> Result<(Vec<u8>, &'static str, f32)> {
        let bad = |e: &dyn std::fmt::Display| ServiceError::InvalidArgument(e.to_string());
        if glb {
            let (_, file) = self.library.bytes(tenant, &owner.0)?;
            let e = GlbAnimationExport {
                glb: &file,
                asset: &owner.1,
                frames: &clean.frames,
                frame_time,
                name: "baked",
            };
            return Ok((export_glb_animation(&e).map_err(|e| bad(&e))?, "glb", 1.0));
        }
        let e = BvhExport {
            skeleton: &clean.skeleton,
            end_site: &owner.1.end_site,
            frames: &clean.frames,
            frame_time,
            unit_scale: owner.2,
        };
        Ok((
            export_bvh(&e).map_err(|e| bad(&e))?.into_bytes(),
            "bvh",
            owner.2,
        ))
    }

    fn bake_blocking(&self, tenant: &str, req: &BakeRequest) -> Result<Value> {
        let bad = |e: &dyn std::fmt::Display| ServiceError::InvalidArgument(e.to_string());
        let glb = match req.format.as_deref() {
            None | Some("bvh") => false,
            Some("glb") => true,
            Some(other) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "format `{other}` is not bvh or glb"
                )));
            }
        };
        // Stage 1: the take, sampled.
        let source = self.library.get(tenant, &req.take)?;
        let rate = req.rate_hz.unwrap_or(60.0);
        let (mut take, clip_name) = sampled(&source.asset, req.clip.as_deref(), rate)?;
        // Stage 2: onto the target. `owner` is the skeleton's own asset (hash, import).
        let mut owner = (
            req.take.clone(),
            source.asset.clone(),
            source.row.unit_scale,
        );
        let mut stem = clip_name;
        let mut retargeted = Value::Null;
        if let Some(onto) = &req.onto {
            let target = self.library.get(tenant, onto)?;
            let (on, f) = retarget(
                &take,
                &target.asset.skeleton,
                &req.source_bone_map,
                &req.bone_map,
            )
            .map_err(|e| bad(&e))?;
            retargeted = json!({"onto": onto, "bones": f.bones, "directionMaxDeg": f.direction_max_deg, "legScale": f.scale});
            stem = format!(
                "{stem}-on-{}",
                target
                    .asset
                    .name
                    .trim_end_matches(".glb")
                    .trim_end_matches(".gltf")
            );
            take = on;
            owner = (onto.clone(), target.asset.clone(), 1.0);
        }
        // Stage 3: the filters.
        let (clean, reports) = req.stack.apply(&take, Mode::Offline).map_err(|e| bad(&e))?;
        // Stage 4: the file, stored by the hash of its bytes.
        let (bytes, ext, scale) = self.file_of(tenant, &owner, &clean, glb, 1.0 / rate as f64)?;
        let name = format!("{stem}-baked.{ext}");
        let l = &self.config.limits;
        let stored = self.library.upload(
            tenant,
            &name,
            &bytes,
            scale,
            l.max_upload_bytes,
            l.upload_bytes_per_tenant,
        )?;
        Ok(json!({
            "asset": serde_json::to_value(stored.info()).map_err(|e| ServiceError::Internal(e.to_string()))?,
            "retarget": retargeted,
            "frames": clean.frame_count(),
            "filters": reports,
        }))
    }
}
