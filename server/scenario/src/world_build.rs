//! The world at tick 0: the `[physics]` settings, the fixed `[[collider]]`s, the
//! `[[character]]`s and the seeded `[[crowd]]`s, over [`SceneBuild`], the state the later
//! stages (timeline, handlers) resolve names against.

use std::collections::BTreeMap;
use std::sync::Arc;

use rigstream_anim::Transform;
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_sim::rigstream_physics::{PhysicsConfig, SceneCollider};
use rigstream_sim::{CharacterAsset, Command, LayerOp, RagdollCommand, World};
use toml::Spanned;

use crate::ScenarioError;
use crate::format::{CharacterDef, ColliderSpec, CrowdDef, PhysicsSpec};
use crate::resolve::{Ctx, clip_of};
use crate::rng::SplitMix64;
use crate::scenario::MAX_CHARACTERS;

/// A scenario being built: its assets, its world, and who is in it.
pub(crate) struct SceneBuild<'a> {
    /// The source and file access.
    pub ctx: Ctx<'a>,
    /// Assets by name.
    pub assets: BTreeMap<String, Arc<CharacterAsset>>,
    /// The world being set up.
    pub world: World,
    /// Character names, by id.
    pub names: Vec<String>,
    /// Character ids of each character or crowd name.
    pub groups: BTreeMap<String, Vec<u32>>,
}

impl SceneBuild<'_> {
    /// The asset `name` refers to.
    pub fn asset_of(&self, name: &Spanned<String>) -> Result<Arc<CharacterAsset>, ScenarioError> {
        self.assets.get(name.get_ref()).cloned().ok_or_else(|| {
            self.ctx.err(
                name.span(),
                format!(
                    "no asset `{}`; assets are {:?}",
                    name.get_ref(),
                    self.assets.keys().collect::<Vec<_>>()
                ),
            )
        })
    }

    /// The character ids a character or crowd name refers to.
    pub fn members(&self, name: &Spanned<String>) -> Result<Vec<u32>, ScenarioError> {
        self.groups.get(name.get_ref()).cloned().ok_or_else(|| {
            self.ctx.err(
                name.span(),
                format!(
                    "no character or crowd `{}`; names are {:?}",
                    name.get_ref(),
                    self.groups.keys().collect::<Vec<_>>()
                ),
            )
        })
    }

    /// The asset of character `id`.
    pub fn asset_of_character(&self, id: u32) -> Arc<CharacterAsset> {
        self.world.characters()[id as usize].asset.clone()
    }

    /// `[physics]`: gravity, the impact threshold and ragdoll-to-ragdoll contacts.
    pub fn physics(&mut self, spec: Option<&PhysicsSpec>) -> Result<(), ScenarioError> {
        let Some(p) = spec else {
            return Ok(());
        };
        let mut config = PhysicsConfig::default();
        if let Some(g) = p.gravity {
            config.gravity = Vec3::from_array(g);
        }
        if let Some(t) = p.impact_threshold_n {
            config.impact_threshold = t;
        }
        if let Some(v) = p.ragdoll_vs_ragdoll {
            config.ragdoll_vs_ragdoll = v;
        }
        if !(config.gravity.is_finite()
            && config.impact_threshold.is_finite()
            && config.impact_threshold >= 0.0)
        {
            return Err(self.ctx.key_err(
                "physics",
                "gravity and impact_threshold_n must be finite (the threshold ≥ 0)",
            ));
        }
        self.world
            .set_physics_config(config)
            .map_err(|e| self.ctx.key_err("physics", e.to_string()))
    }

    /// `[[collider]]`: the ground, boxes and spheres ragdolls collide with.
    pub fn colliders(&mut self, specs: &[ColliderSpec]) -> Result<(), ScenarioError> {
        let ctx = self.ctx;
        for c in specs {
            let collider = match c.kind.get_ref().as_str() {
                "ground" => SceneCollider::Ground { y: c.y },
                "box" => SceneCollider::Box {
                    center: Vec3::from_array(c.center),
                    half_extents: Vec3::from_array(c.half_extents.ok_or_else(|| {
                        ctx.err(c.kind.span(), "a box collider needs `half_extents`")
                    })?),
                    yaw_deg: c.yaw_deg,
                },
                "sphere" => SceneCollider::Sphere {
                    center: Vec3::from_array(c.center),
                    radius: c.radius.ok_or_else(|| {
                        ctx.err(c.kind.span(), "a sphere collider needs `radius`")
                    })?,
                },
                other => {
                    return Err(ctx.err(
                        c.kind.span(),
                        format!("unknown collider kind `{other}`; use ground, box or sphere"),
                    ));
                }
            };
            self.world
                .add_collider(collider)
                .map_err(|e| ctx.err(c.kind.span(), e.to_string()))?;
        }
        Ok(())
    }

    /// `[[character]]`: each spawned where it stands, its clip looping, its ragdoll attached
    /// when asked.
    pub fn characters(&mut self, defs: &[CharacterDef]) -> Result<(), ScenarioError> {
        let ctx = self.ctx;
        for c in defs {
            let asset = self.asset_of(&c.asset)?;
            if self.groups.contains_key(c.name.get_ref()) {
                return Err(ctx.err(
                    c.name.span(),
                    format!("character `{}` is defined twice", c.name.get_ref()),
                ));
            }
            let t = Transform {
                translation: Vec3::from_array(c.position),
                rotation: Quat::from_rotation_y(c.yaw_deg.to_radians()),
                scale: Vec3::ONE,
            };
            let id = self.world.spawn(asset.clone(), t);
            let apply = |world: &mut World, cmd| {
                world
                    .apply(id, cmd)
                    .map_err(|e| ctx.err(c.name.span(), e.to_string()))
            };
            if let Some(clip) = &c.clip {
                let clip = clip_of(&ctx, &asset, clip)?;
                apply(&mut self.world, Command::play_looping(clip))?;
            }
            if c.ragdoll {
                apply(&mut self.world, Command::Ragdoll(RagdollCommand::Animate))?;
            }
            self.names.push(c.name.get_ref().clone());
            self.groups.insert(c.name.get_ref().clone(), vec![id]);
        }
        Ok(())
    }

    /// `[[crowd]]`: `count` members each, every clip, place, heading, speed and phase drawn
    /// from the seed and the crowd's name (the same crowd on every machine and run).
    pub fn crowds(&mut self, defs: &[CrowdDef], seed: u64) -> Result<(), ScenarioError> {
        let ctx = self.ctx;
        // Every single character counts toward the limit.
        let mut total = self.names.len() as u32;
        for crowd in defs {
            let asset = self.asset_of(&crowd.asset)?;
            let count = *crowd.count.get_ref();
            total = total.saturating_add(count);
            if total > MAX_CHARACTERS {
                return Err(ctx.err(
                    crowd.count.span(),
                    format!("`count`: {total} characters is over the limit of {MAX_CHARACTERS}"),
                ));
            }
            if crowd.clips.is_empty() {
                return Err(ctx.err(crowd.name.span(), "a crowd needs at least one clip"));
            }
            let clips: Vec<u16> = crowd
                .clips
                .iter()
                .map(|c| clip_of(&ctx, &asset, c))
                .collect::<Result<_, _>>()?;
            let mut rng = SplitMix64::new(seed ^ SplitMix64::hash(crowd.name.get_ref()));
            let mut ids = Vec::with_capacity(count as usize);
            for i in 0..count {
                ids.push(self.crowd_member(crowd, &asset, &clips, &mut rng)?);
                self.names.push(format!("{}{i}", crowd.name.get_ref()));
            }
            self.groups.insert(crowd.name.get_ref().clone(), ids);
        }
        Ok(())
    }

    /// One crowd member: its clip, position, heading, speed and phase drawn in that order.
    fn crowd_member(
        &mut self,
        crowd: &CrowdDef,
        asset: &Arc<CharacterAsset>,
        clips: &[u16],
        rng: &mut SplitMix64,
    ) -> Result<u32, ScenarioError> {
        let clip = clips[rng.below(clips.len() as u64) as usize];
        let x = (rng.unit() - 0.5) * crowd.area[0];
        let z = (rng.unit() - 0.5) * crowd.area[1];
        let yaw = rng.unit() * std::f32::consts::TAU;
        let speed = crowd.speed[0] + rng.unit() * (crowd.speed[1] - crowd.speed[0]);
        let phase = rng.unit();
        let t = Transform {
            translation: Vec3::new(x, 0.0, z),
            rotation: Quat::from_rotation_y(yaw),
            scale: Vec3::ONE,
        };
        let id = self.world.spawn(asset.clone(), t);
        let ctx = self.ctx;
        let err = |e: rigstream_sim::SimError| ctx.err(crowd.name.span(), e.to_string());
        let on_base = |op| Command::Layer { layer: 0, op };
        self.world
            .apply(id, Command::play_looping(clip))
            .map_err(err)?;
        self.world
            .apply(id, on_base(LayerOp::Speed(speed)))
            .map_err(err)?;
        if crowd.random_phase {
            let d = asset.clips[clip as usize].duration();
            self.world
                .apply(id, on_base(LayerOp::Seek(phase * d)))
                .map_err(err)?;
        }
        Ok(id)
    }
}
