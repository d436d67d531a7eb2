//! What happens when: `[[timeline]]` entries resolved into commands by tick, `[[on]]`
//! handlers checked against every character they can run for, and the camera keys' order.

use std::collections::BTreeMap;
use std::sync::Arc;

use rigstream_sim::{CharacterAsset, Command, EventKind};

use crate::ScenarioError;
use crate::format::{CameraKey, Handler, TimelineEntry};
use crate::resolve::{Ctx, clip_of, resolve_action};
use crate::scenario::ResolvedHandler;
use crate::world_build::SceneBuild;

impl SceneBuild<'_> {
    /// `[[timeline]]`: each entry's action for every member of its character or crowd, at
    /// its tick; the entries must come in time order.
    pub fn timeline(
        &self,
        entries: &[TimelineEntry],
        tick_rate: u32,
    ) -> Result<BTreeMap<u64, Vec<(u32, Command)>>, ScenarioError> {
        let ctx = &self.ctx;
        let mut timeline: BTreeMap<u64, Vec<(u32, Command)>> = BTreeMap::new();
        let mut last_tick = 0u64;
        for entry in entries {
            let tick = entry_tick(ctx, entry, tick_rate)?;
            if tick < last_tick {
                let at = entry.at.as_ref().map(|a| a.span());
                let span = at.or_else(|| entry.tick.as_ref().map(|t| t.span()));
                return Err(ctx.err(
                    span.unwrap_or(0..0),
                    format!(
                        "timeline out of order: tick {tick} comes after tick {last_tick}; list \
                         entries by time"
                    ),
                ));
            }
            last_tick = tick;
            let who = entry.action.character.as_ref().ok_or_else(|| {
                ctx.err(entry.action.op.span(), "a timeline entry needs `character`")
            })?;
            for id in self.members(who)? {
                let cmd = resolve_action(ctx, &entry.action, &self.asset_of_character(id))?;
                timeline.entry(tick).or_default().push((id, cmd));
            }
        }
        Ok(timeline)
    }

    /// `[[on]]`: each handler's event, its filters, and every action it may run, checked
    /// for each asset among the characters it listens to.
    pub fn handlers(&self, specs: &[Handler]) -> Result<Vec<ResolvedHandler>, ScenarioError> {
        let mut handlers = Vec::with_capacity(specs.len());
        for h in specs {
            let kind = EventKind::from_name(h.event.get_ref()).ok_or_else(|| {
                self.ctx.err(
                    h.event.span(),
                    format!(
                        "unknown event `{}`; use clip_started, clip_ended, clip_looped, marker, \
                         fade_finished or blend_transition",
                        h.event.get_ref()
                    ),
                )
            })?;
            let characters = match &h.character {
                None => None,
                Some(c) => Some(self.members(c)?),
            };
            self.check_handler(h, characters.as_deref())?;
            handlers.push(ResolvedHandler {
                kind,
                characters,
                clip: h.clip.as_ref().map(|c| c.get_ref().clone()),
                marker: h.marker.as_ref().map(|m| m.get_ref().clone()),
                then: h.then.clone(),
            });
        }
        Ok(handlers)
    }

    /// Checks a handler's clip and marker filters and its actions against the asset of
    /// every character it can run for (`None`: all), each asset once.
    fn check_handler(&self, h: &Handler, characters: Option<&[u32]>) -> Result<(), ScenarioError> {
        let ctx = &self.ctx;
        let all: Vec<u32>;
        let candidates = match characters {
            Some(c) => c,
            None => {
                all = (0..self.world.characters().len() as u32).collect();
                &all
            }
        };
        let mut seen_assets: Vec<*const CharacterAsset> = Vec::new();
        for &id in candidates {
            let asset = self.asset_of_character(id);
            if seen_assets.contains(&Arc::as_ptr(&asset)) {
                continue;
            }
            seen_assets.push(Arc::as_ptr(&asset));
            if let Some(c) = &h.clip {
                clip_of(ctx, &asset, c)?;
            }
            if let Some(m) = &h.marker
                && asset.find_marker(m.get_ref()).is_none()
            {
                return Err(ctx.err(
                    m.span(),
                    format!("asset `{}` has no marker `{}`", asset.name, m.get_ref()),
                ));
            }
            for a in &h.then {
                match &a.character {
                    Some(c) => {
                        for t in self.members(c)? {
                            resolve_action(ctx, a, &self.asset_of_character(t))?;
                        }
                    }
                    None => {
                        resolve_action(ctx, a, &asset)?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// The tick of a timeline entry: from `at` (round(at × rate) + 1) or `tick` (≥ 1), exactly
/// one of them.
fn entry_tick(ctx: &Ctx<'_>, entry: &TimelineEntry, tick_rate: u32) -> Result<u64, ScenarioError> {
    match (&entry.at, &entry.tick) {
        (Some(at), None) => {
            let s = *at.get_ref();
            if !(s.is_finite() && s >= 0.0) {
                return Err(ctx.err(at.span(), "`at` must be seconds ≥ 0"));
            }
            Ok((s * tick_rate as f32).round() as u64 + 1)
        }
        (None, Some(t)) if *t.get_ref() >= 1 => Ok(*t.get_ref()),
        (None, Some(t)) => Err(ctx.err(t.span(), "`tick` starts at 1 (the first computed tick)")),
        _ => Err(ctx.err(
            entry.action.op.span(),
            "a timeline entry needs exactly one of `at` (seconds) or `tick`",
        )),
    }
}

/// Camera keys must come in time order.
pub(crate) fn check_camera(ctx: &Ctx<'_>, keys: &[CameraKey]) -> Result<(), ScenarioError> {
    for w in keys.windows(2) {
        if w[1].t.get_ref() < w[0].t.get_ref() {
            return Err(ctx.err(w[1].t.span(), "camera keys out of order: list them by time"));
        }
    }
    Ok(())
}
