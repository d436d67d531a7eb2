//! The assets a scene's characters play, each known by an [`AssetId`]: what characters of one
//! kind need on the wire (their library import and [`ChainSource`]), what a saved state
//! calls them, and their levels of detail for viewers (built once per asset).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use rigstream_codec::{ChainSource, Channels, channels_from_clip};
use rigstream_scenario::{Runner, Scenario};
use rigstream_sim::{CharacterAsset, IkChain};

use super::viewers::ViewAsset;
use crate::error::{Result, ServiceError};
use crate::library::{AssetLibrary, Imported};

/// A `CharacterAdded` without its skeleton and its codec layout: the ids, the asset hash and
/// the envelope (part of a first estimate until the scene measures one; viewers'
/// accountants correct the rest).
const ADDED_OVERHEAD_BYTES: u32 = 64;

/// The codec layout's bytes per joint in a first estimate (the Fox's: 1.5 kB for 26
/// joints).
const LAYOUT_BYTES_PER_JOINT: u32 = 60;

/// A scene's name for one of its character assets, given when the asset is registered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(super) struct AssetId(u32);

/// What characters of one kind need on the wire.
#[derive(Debug)]
pub(super) struct AssetEntry {
    /// The library's import (hash, wire skeleton description).
    pub imported: Arc<Imported>,
    /// What the codec's chains are built from.
    pub source: ChainSource,
}

/// One registered asset.
#[derive(Debug)]
struct Record {
    /// The wire side, when the asset came from the library.
    entry: Option<Arc<AssetEntry>>,
    /// What a saved state calls it: `scenario:<name>` or `hash:<sha256>`.
    save_key: String,
}

/// Every asset of a scene by [`AssetId`], and by upload hash.
///
/// Characters hold their asset as an `Arc<CharacterAsset>` and the simulation gives assets
/// no id of their own, so [`AssetTable::id_of`] finds a character's id by the `Arc`'s
/// address, in this one index. The table holds a clone of every `Arc` it registered, so no
/// registered address is freed and reused while the table lives.
#[derive(Debug, Default)]
pub(super) struct AssetTable {
    records: HashMap<AssetId, Record>,
    by_address: HashMap<usize, AssetId>,
    held: Vec<Arc<CharacterAsset>>,
    by_hash: HashMap<String, AssetId>,
    /// The scenario's file names (as it writes them) with the content hash each resolved
    /// to, by file: what its revision is recorded with.
    pub files: std::collections::BTreeMap<String, String>,
    /// Each asset's viewer-budget side, built the first time a viewer's grid needs it
    /// (`None`: the asset has no library import, or its levels of detail did not build).
    views: HashMap<AssetId, Option<ViewAsset>>,
}

/// The identity [`AssetTable`] looks characters' assets up by.
fn address(asset: &Arc<CharacterAsset>) -> usize {
    Arc::as_ptr(asset) as usize
}

impl AssetTable {
    /// Registers `asset` (again: the same id) and returns its id.
    fn register(
        &mut self,
        asset: &Arc<CharacterAsset>,
        entry: Option<Arc<AssetEntry>>,
        save_key: String,
    ) -> AssetId {
        if let Some(&id) = self.by_address.get(&address(asset)) {
            return id;
        }
        let id = AssetId(self.held.len() as u32);
        self.by_address.insert(address(asset), id);
        self.held.push(asset.clone());
        self.records.insert(id, Record { entry, save_key });
        id
    }

    /// The number of assets registered (asset ids are `0..len`).
    pub fn len(&self) -> usize {
        self.held.len()
    }

    /// A character asset's index as the view crate's tables hold it, with its viewer-budget
    /// side for `table` at `hz` (built on first use: levels of detail from its clips at the
    /// tick rate, against the preview profile's 1 mm, and its bounding sphere).
    pub fn lod(
        &mut self,
        asset: &Arc<CharacterAsset>,
        hz: u32,
        table: &rigstream_view::TierTable,
    ) -> Option<(u16, &ViewAsset)> {
        let id = self.id_of(asset)?;
        let index = u16::try_from(id.0).ok()?;
        if !self.views.contains_key(&id) {
            let entry = self.records.get(&id).and_then(|r| r.entry.clone());
            let built = entry.and_then(|e| view_asset(asset, &e, hz, table));
            self.views.insert(id, built);
        }
        let va = self.views.get(&id)?.as_ref()?;
        Some((index, va))
    }

    /// The viewer-budget side of the asset with view index `index`, once built
    /// ([`AssetTable::lod`]).
    pub fn view_asset(&self, index: u16) -> Option<&ViewAsset> {
        self.views.get(&AssetId(u32::from(index)))?.as_ref()
    }

    /// Every asset the scene holds.
    pub fn held(&self) -> impl Iterator<Item = &Arc<CharacterAsset>> {
        self.held.iter()
    }

    /// The id of a character's asset.
    pub fn id_of(&self, asset: &Arc<CharacterAsset>) -> Option<AssetId> {
        self.by_address.get(&address(asset)).copied()
    }

    /// The `skeleton_id` the wire gives a character's asset's skeleton: its [`AssetId`] + 1
    /// (0 means none on the wire).
    pub fn skeleton_id(&self, asset: &Arc<CharacterAsset>) -> Option<u32> {
        self.id_of(asset).map(|AssetId(i)| i.saturating_add(1))
    }

    /// The wire side of a character's asset (none for an asset not from the library).
    pub fn entry(&self, asset: &Arc<CharacterAsset>) -> Option<&Arc<AssetEntry>> {
        self.id_of(asset)
            .and_then(|id| self.records.get(&id))
            .and_then(|r| r.entry.as_ref())
    }

    /// What a saved state calls a character's asset (empty: unknown).
    pub fn save_key(&self, asset: &Arc<CharacterAsset>) -> String {
        self.id_of(asset)
            .and_then(|id| self.records.get(&id))
            .map(|r| r.save_key.clone())
            .unwrap_or_default()
    }

    /// The asset uploaded with `hash`, if the scene uses it.
    pub fn by_hash(&self, hash: &str) -> Option<&Arc<CharacterAsset>> {
        self.by_hash.get(hash).map(|id| &self.held[id.0 as usize])
    }

    /// Every asset uploaded by hash, with its hash.
    pub fn hashed(&self) -> impl Iterator<Item = (&str, &Arc<CharacterAsset>)> {
        self.by_hash
            .iter()
            .map(|(h, id)| (h.as_str(), &self.held[id.0 as usize]))
    }

    /// Registers an asset the scene imported from the library by hash (a spawn).
    pub fn add_uploaded(
        &mut self,
        hash: &str,
        asset: &Arc<CharacterAsset>,
        imported: Arc<Imported>,
    ) {
        let entry = Arc::new(AssetEntry {
            imported,
            source: chain_source(asset),
        });
        let id = self.register(asset, Some(entry), format!("hash:{hash}"));
        self.by_hash.insert(hash.to_owned(), id);
    }
}

/// An asset's levels of detail and `CharacterAdded` size (`None`, logged, when its clips
/// do not sample on its skeleton).
fn view_asset(
    asset: &CharacterAsset,
    entry: &AssetEntry,
    hz: u32,
    table: &rigstream_view::TierTable,
) -> Option<ViewAsset> {
    let lod = rigstream_view::JointLodBuilder::new(&asset.skeleton, &asset.clips)
        .sample_hz(hz as f32)
        .build(table);
    match lod {
        Ok(lod) => Some(ViewAsset {
            sphere: bounding_sphere(&entry.imported.asset, (lod.centre_m, lod.radius_m)),
            lod,
            joint_count: asset.skeleton.joint_count(),
            added_bytes: ADDED_OVERHEAD_BYTES
                + LAYOUT_BYTES_PER_JOINT * asset.skeleton.joint_count() as u32,
            skeleton_bytes: prost::Message::encoded_len(&entry.imported.description) as u32,
        }),
        Err(err) => {
            tracing::warn!(asset = %asset.name, "no levels of detail: {err}");
            None
        }
    }
}

/// The smallest radius a character's sphere is given, so that no character is invisible to
/// viewers (a one-joint asset's joints span nothing).
pub(super) const MIN_SPHERE_RADIUS_M: f32 = 0.05;

/// An asset's bounding sphere in model metres at its scale: around its meshes' vertices at
/// the rest pose (skinned ones skinned, rigid ones placed by their joint), or `joints` (the
/// joints' sphere over the clips) when it has no mesh; never below [`MIN_SPHERE_RADIUS_M`].
fn bounding_sphere(
    asset: &rigstream_assets::Asset,
    joints: (rigstream_anim::glam::Vec3, f32),
) -> (rigstream_anim::glam::Vec3, f32) {
    use rigstream_anim::glam::{Affine3A, Vec3};
    let sk = &asset.skeleton;
    let mut model = vec![Affine3A::IDENTITY; sk.joint_count()];
    let posed = rigstream_anim::local_to_model(sk, sk.rest_pose(), &Affine3A::IDENTITY, &mut model);
    let mut points: Vec<Vec3> = asset.rest_vertices().into_iter().map(|(p, _)| p).collect();
    if posed.is_ok() {
        for m in asset.meshes.iter().filter(|m| m.skin.is_none()) {
            let Some(place) = model.get(usize::from(m.joint)) else {
                continue;
            };
            points.extend(
                m.primitive
                    .positions
                    .iter()
                    .map(|p| place.transform_point3(*p)),
            );
        }
    }
    points.retain(|p| p.is_finite());
    let (centre, radius) = if points.is_empty() {
        joints
    } else {
        let lo = points.iter().fold(Vec3::INFINITY, |a, p| a.min(*p));
        let hi = points.iter().fold(Vec3::NEG_INFINITY, |a, p| a.max(*p));
        let centre = (lo + hi) * 0.5;
        let radius = points.iter().fold(0.0f32, |r, p| r.max(p.distance(centre)));
        (centre, radius)
    };
    (centre, radius.max(MIN_SPHERE_RADIUS_M))
}

/// The codec's view of an asset: the channels its clips and IK chains animate.
fn chain_source(a: &CharacterAsset) -> ChainSource {
    let n = a.skeleton.joint_count();
    let mut channels = vec![Channels::NONE; n];
    for clip in &a.clips {
        for (c, k) in channels
            .iter_mut()
            .zip(channels_from_clip(&a.skeleton, clip))
        {
            c.rotation |= k.rotation;
            c.translation |= k.translation;
            c.scale |= k.scale;
        }
    }
    for chain in &a.ik {
        let joints: Vec<u16> = match chain {
            IkChain::TwoBone { root, mid, .. } => vec![*root, *mid],
            IkChain::LookAt { joint, .. } => vec![*joint],
        };
        for j in joints {
            channels[j as usize].rotation = true;
        }
    }
    ChainSource {
        parents: a.skeleton.parents().to_vec(),
        rest: a.skeleton.rest_pose().to_vec(),
        channels,
        world: Channels::ALL,
        morph_defaults: a.skeleton.default_morph_weights(),
        physics: false,
    }
}

/// The file name errors in a scene's scenario are reported against.
const SCENE_PATH: &str = "scene.toml";

/// Loads a scenario whose asset files resolve in the tenant's library, and registers its
/// assets (`scenario:<name>`; those from the library also by hash).
pub(super) fn load_scenario(
    library: &AssetLibrary,
    tenant: &str,
    text: &str,
) -> Result<(Runner, AssetTable)> {
    let resolved = std::cell::RefCell::new(HashMap::<String, Arc<Imported>>::new());
    let resolve = |file: &str, _unit_scale: f32| {
        let imported = library.resolve(tenant, file)?;
        let asset = (*imported.asset).clone();
        resolved.borrow_mut().insert(file.to_owned(), imported);
        Ok(asset)
    };
    let scenario = Scenario::from_str_with_files(
        text,
        Path::new(SCENE_PATH),
        0,
        &resolve,
        &bundled_ragdoll_file,
    )
    .map_err(|e| ServiceError::InvalidArgument(format!("scenario {e}")))?;
    let resolved = resolved.into_inner();
    let mut table = AssetTable {
        files: resolved
            .iter()
            .map(|(f, i)| (f.clone(), i.row.hash.clone()))
            .collect(),
        ..AssetTable::default()
    };
    for (name, ca) in &scenario.assets {
        let imported = scenario.asset_files.get(name).and_then(|f| resolved.get(f));
        let transform = scenario.asset_transforms.get(name).copied();
        let imported = match imported {
            Some(i) => Some(as_drawn(i, transform)?),
            None => None,
        };
        let imported = imported.as_ref();
        let entry = imported.map(|imported| {
            Arc::new(AssetEntry {
                imported: imported.clone(),
                source: chain_source(ca),
            })
        });
        let id = table.register(ca, entry, format!("scenario:{name}"));
        if let Some(imported) = imported {
            table.by_hash.entry(imported.row.hash.clone()).or_insert(id);
        }
    }
    Ok((Runner::new(scenario), table))
}

/// The library's import of a file as the scenario uses it: with the asset's `scale` and
/// `up_axis` applied (`rigstream_assets::ImportTransform`), so the skeleton description
/// subscribers get and the meshes the server draws match the poses the simulation computes.
/// The content hash stays the file's.
fn as_drawn(
    imported: &Arc<Imported>,
    transform: Option<rigstream_assets::ImportTransform>,
) -> Result<Arc<Imported>> {
    let Some(t) = transform.filter(|t| !t.is_identity()) else {
        return Ok(imported.clone());
    };
    let asset = t
        .apply((*imported.asset).clone())
        .map_err(|e| ServiceError::InvalidArgument(format!("scenario asset transform: {e}")))?;
    Ok(Arc::new(Imported {
        row: imported.row.clone(),
        description: crate::convert::skeleton_description(&imported.row.hash, &asset),
        asset: Arc::new(asset),
    }))
}

/// The scene's imports by content hash, as drawn (see [`as_drawn`]): what the server's
/// renders of this scene upload.
pub(crate) fn drawn_assets(table: &AssetTable) -> HashMap<String, Arc<Imported>> {
    table
        .held()
        .filter_map(|a| table.entry(a))
        .map(|e| (e.imported.row.hash.clone(), e.imported.clone()))
        .collect()
}

/// Where the bundled ragdoll overrides live (beside the bundled assets).
const BUNDLED_RAGDOLLS: &str = "examples/ragdolls";

/// A scenario's `ragdoll_file` on the server: found by file name among the bundled ragdoll
/// overrides (`examples/ragdolls`), as asset files are found by name in the store, so an
/// example scenario loads on the server as it does from disk. Anything else should be
/// inlined as `ragdoll = { … }`.
pub(crate) fn bundled_ragdoll_file(file: &str) -> std::result::Result<String, String> {
    let name = file.rsplit(['/', '\\']).next().unwrap_or(file);
    let missing = || {
        format!(
            "no bundled ragdoll overrides `{name}` (the server reads only those of \
             {BUNDLED_RAGDOLLS}); inline them as `ragdoll = {{ … }}`"
        )
    };
    if name.is_empty() || name.starts_with('.') || !name.ends_with(".toml") {
        return Err(missing());
    }
    let dir = crate::config::bundled(Path::new(BUNDLED_RAGDOLLS)).map_err(|_| missing())?;
    let path = dir.join(name);
    let len = std::fs::metadata(&path).map_err(|_| missing())?.len();
    if len > rigstream_scenario::MAX_RAGDOLL_FILE_BYTES {
        return Err(format!(
            "{name}: {len} bytes; a ragdoll file may have at most {}",
            rigstream_scenario::MAX_RAGDOLL_FILE_BYTES
        ));
    }
    std::fs::read_to_string(&path).map_err(|e| format!("{name}: {e}"))
}
