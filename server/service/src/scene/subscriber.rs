//! One subscriber as its scene holds it: the [`SubOptions`] it asked for, its transport side
//! (queue, control, gauge) and its per-tick [`SubState`].

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use rigstream_anim::glam::Vec3;
use rigstream_codec::{ChainKey, Profile};
use rigstream_proto::v1 as pb;
use rigstream_sim::CharacterAsset;

use super::handle::{Batch, SubControl};
use crate::error::{Result, ServiceError};

/// The rate divisors a subscriber may ask for (60 Hz scenes: 60, 30, 20, 15 and 10 Hz).
const RATE_DIVISORS: [u32; 5] = [1, 2, 3, 4, 6];

/// Which characters a subscriber watches.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Filter {
    /// Every character.
    All,
    /// These ids (looked up, not matched against every character).
    Ids(BTreeSet<u32>),
    /// Characters whose world position is within `radius` of `center`.
    Sphere(Vec3, f32),
}

/// What a subscriber asked for, checked.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SubOptions {
    /// Which characters.
    pub filter: Filter,
    /// The codec profile.
    pub profile: Profile,
    /// Every `rate`-th tick.
    pub rate: u32,
    /// The joints it wants by name (none: all).
    pub joints: Option<Vec<String>>,
    /// Whether it wants animation events.
    pub events: bool,
    /// The request's first view, checked, until the scene makes the subscriber a viewer
    /// with it (`super::viewers`).
    pub view: Option<rigstream_view::View>,
}

impl SubOptions {
    /// Checks a subscribe request.
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] naming the field; [`ServiceError::TooLarge`] for
    /// lists over their caps.
    pub fn from_request(req: &pb::SubscribeRequest) -> Result<SubOptions> {
        let rate = if req.rate_divisor == 0 {
            1
        } else {
            req.rate_divisor
        };
        if !RATE_DIVISORS.contains(&rate) {
            return Err(ServiceError::InvalidArgument(format!(
                "rate_divisor must be 1, 2, 3, 4 or 6, got {rate}"
            )));
        }
        let profile = match pb::Profile::try_from(req.profile) {
            Ok(pb::Profile::Unspecified | pb::Profile::Preview) => Profile::Preview,
            Ok(pb::Profile::Exact) => Profile::Exact,
            Ok(pb::Profile::Raw) => Profile::Raw,
            Ok(pb::Profile::Crowd) => Profile::Crowd,
            Err(_) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "profile {} is not a Profile value",
                    req.profile
                )));
            }
        };
        if req.character_ids.len() > 100_000 || req.joints.len() > 1024 {
            return Err(ServiceError::TooLarge(
                "at most 100,000 character_ids and 1,024 joints".into(),
            ));
        }
        Ok(SubOptions {
            filter: Filter::from_request(req)?,
            profile,
            rate,
            joints: (!req.joints.is_empty()).then(|| req.joints.clone()),
            events: req.events,
            view: req
                .view
                .as_ref()
                .map(rigstream_api::check_view)
                .transpose()
                .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?,
        })
    }

    /// The wire name of the profile.
    pub fn wire_profile(&self) -> pb::Profile {
        match self.profile {
            Profile::Exact => pb::Profile::Exact,
            Profile::Preview => pb::Profile::Preview,
            Profile::Raw => pb::Profile::Raw,
            Profile::Crowd => pb::Profile::Crowd,
        }
    }

    /// Checks the joint list against the scene's assets: a list of which no name is a
    /// joint of any of them is refused (it would stream nothing a client asked for).
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] naming the first names asked for.
    pub fn check_joints<'a>(
        &self,
        mut assets: impl Iterator<Item = &'a Arc<CharacterAsset>>,
    ) -> Result<()> {
        let Some(names) = &self.joints else {
            return Ok(());
        };
        if assets.any(|a| names.iter().any(|n| a.skeleton.find(n).is_some())) {
            return Ok(());
        }
        let shown: Vec<&str> = names.iter().take(5).map(String::as_str).collect();
        Err(ServiceError::InvalidArgument(format!(
            "joints {shown:?}{}: no character asset of this scene has a joint of those names",
            if names.len() > 5 { " …" } else { "" }
        )))
    }

    /// The chain a character of `asset` is streamed on: the profile, rate and the joints
    /// of the request that the skeleton has (sorted; none when no name matches).
    pub fn chain_key(&self, asset: &CharacterAsset) -> ChainKey {
        let joints = self.joints.as_ref().and_then(|names| {
            let mut j: Vec<u16> = names
                .iter()
                .filter_map(|n| asset.skeleton.find(n).map(|i| i as u16))
                .collect();
            j.sort_unstable();
            j.dedup();
            (!j.is_empty()).then(|| Arc::<[u16]>::from(j))
        });
        ChainKey {
            profile: self.profile,
            rate_divisor: self.rate,
            joints,
        }
    }
}

impl Filter {
    fn from_request(req: &pb::SubscribeRequest) -> Result<Filter> {
        if let Some(s) = &req.interest {
            let c = s.center.unwrap_or_default();
            if !(s.radius.is_finite()
                && s.radius >= 0.0
                && c.x.is_finite()
                && c.y.is_finite()
                && c.z.is_finite())
            {
                return Err(ServiceError::InvalidArgument(
                    "interest needs a finite center and a radius ≥ 0".into(),
                ));
            }
            Ok(Filter::Sphere(Vec3::new(c.x, c.y, c.z), s.radius))
        } else if req.character_ids.is_empty() {
            Ok(Filter::All)
        } else {
            Ok(Filter::Ids(
                req.character_ids.iter().map(|&i| i as u32).collect(),
            ))
        }
    }
}

/// What changes tick by tick for one subscriber.
#[derive(Debug, Default)]
pub(super) struct SubState {
    /// The characters it streams, with their chain (changed only through
    /// [`SubState::add_member`], [`SubState::remove_member`] and [`SubState::clear_members`],
    /// which keep `members_hash`).
    pub members: BTreeMap<u32, ChainKey>,
    /// An order-free hash of `members` (the wrapping sum of each member's hash): subscribers
    /// whose members are equal have equal hashes, which is how the fan-out finds the
    /// subscribers that can share one built frame before comparing their members.
    pub members_hash: u64,
    /// Members that joined since its last frame (they get `CharacterAdded` and a keyframe).
    pub fresh: BTreeSet<u32>,
    /// Members that left since its last frame.
    pub removed: Vec<u64>,
    /// Events kept until its next frame.
    pub event_buf: Vec<pb::Event>,
    /// The tick since which its queue has been full.
    pub behind_since: Option<u64>,
    /// Frames it missed since its last frame.
    pub skipped: u64,
    /// The world epoch its members belong to.
    pub epoch: u64,
    /// What this tick's fan-out queued to it (a viewer's accountant records it).
    pub sent: super::viewers::Sent,
    /// The `skeleton_id`s whose full description it was sent in this epoch: later
    /// `CharacterAdded`s of them carry only the id.
    pub skeletons: BTreeSet<u32>,
}

impl SubState {
    /// Adds member `id` streamed on `key`.
    pub fn add_member(&mut self, id: u32, key: ChainKey) {
        self.members_hash = self.members_hash.wrapping_add(member_hash(id, &key));
        if let Some(old) = self.members.insert(id, key) {
            self.members_hash = self.members_hash.wrapping_sub(member_hash(id, &old));
        }
    }

    /// Removes member `id`, returning its chain key.
    pub fn remove_member(&mut self, id: u32) -> Option<ChainKey> {
        let key = self.members.remove(&id)?;
        self.members_hash = self.members_hash.wrapping_sub(member_hash(id, &key));
        Some(key)
    }

    /// Removes every member.
    pub fn clear_members(&mut self) {
        self.members.clear();
        self.members_hash = 0;
    }

    /// Whether this tick's frame depends only on the members and the buffered events: no
    /// member joined or left since the last frame, no tick was skipped and no resync is due.
    /// Such frames are equal for subscribers with equal members and events.
    pub fn is_steady(&self, resync: bool) -> bool {
        !resync && self.fresh.is_empty() && self.removed.is_empty() && self.skipped == 0
    }
}

/// One member's share of [`SubState::members_hash`].
fn member_hash(id: u32, key: &ChainKey) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::hash::DefaultHasher::new();
    (id, key).hash(&mut h);
    h.finish()
}

/// A subscriber: its options, transport side and state.
pub(super) struct Sub {
    /// What it asked for.
    pub options: SubOptions,
    /// Its bounded queue.
    pub tx: tokio::sync::mpsc::Sender<Batch>,
    /// Resync requests and the close reason, shared with the transport.
    pub control: Arc<SubControl>,
    /// Its transport's subscriber gauge.
    pub gauge: prometheus_client::metrics::gauge::Gauge,
    /// Per-tick state.
    pub state: SubState,
    /// Its viewer, once it sent a valid view (`super::viewers`).
    pub viewer: Option<super::viewers::ViewerState>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_map_to_filters_and_defaults() {
        let o = SubOptions::from_request(&pb::SubscribeRequest::default()).unwrap();
        assert_eq!(o.filter, Filter::All);
        assert_eq!((o.rate, o.profile, o.joints), (1, Profile::Preview, None));
        let ids = SubOptions::from_request(&pb::SubscribeRequest {
            character_ids: vec![3, 1, 3],
            rate_divisor: 2,
            profile: pb::Profile::Exact as i32,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(ids.filter, Filter::Ids([1, 3].into()));
        assert_eq!((ids.rate, ids.profile), (2, Profile::Exact));
    }

    #[test]
    fn bad_requests_name_the_field() {
        let bad =
            |req: pb::SubscribeRequest| SubOptions::from_request(&req).unwrap_err().to_string();
        assert!(
            bad(pb::SubscribeRequest {
                rate_divisor: 5,
                ..Default::default()
            })
            .contains("rate_divisor")
        );
        assert!(
            bad(pb::SubscribeRequest {
                profile: 99,
                ..Default::default()
            })
            .contains("profile 99")
        );
        assert!(
            bad(pb::SubscribeRequest {
                interest: Some(pb::Sphere {
                    center: None,
                    radius: f32::NAN,
                }),
                ..Default::default()
            })
            .contains("interest")
        );
    }
}
