//! The crate's one error type.

use thiserror::Error;

/// Everything a view, a tier table, a grid or a joint level of detail can refuse. Each
/// message names the field and says what to send instead; the service passes it to the
/// subscriber as the reason, and the stream goes on with the last valid view.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ViewError {
    /// A coordinate, angle or count that must be finite is NaN or infinite.
    ///
    /// To fix: send finite values in the unit named.
    #[error("{field} is {got}; send finite {unit}")]
    NotFinite {
        /// The field, as the view message names it (`camera.position.x`).
        field: &'static str,
        /// The value received.
        got: f32,
        /// What the field holds (`metres`, `radians`).
        unit: &'static str,
    },
    /// A number outside the range the field allows.
    ///
    /// To fix: send a value inside `min..=max` (the message gives both).
    #[error("{field} is {got}; send {unit} from {min} to {max}")]
    OutOfRange {
        /// The field, as the view message names it (`camera.vfov_rad`, `budget_bytes_per_s`).
        field: &'static str,
        /// The value received.
        got: f64,
        /// The smallest value allowed (exclusive where the field's docs say so).
        min: f64,
        /// The largest value allowed.
        max: f64,
        /// What the field holds.
        unit: &'static str,
    },
    /// An orientation quaternion too short to normalise (all zeros, or nearly).
    ///
    /// To fix: send a unit quaternion `(x, y, z, w)`; the identity looks along -z.
    #[error(
        "camera.orientation has length {length}; send a unit quaternion (x, y, z, w), e.g. (0, 0, 0, 1) to look along -z"
    )]
    ZeroOrientation {
        /// The quaternion's length.
        length: f32,
    },
    /// View updates arrive faster than [`crate::VIEW_UPDATES_PER_S`] (after the burst).
    ///
    /// To fix: send at most that many views a second; the last valid view stays in force.
    #[error(
        "view updates come faster than {per_s} a second; wait {retry_after_ms} ms (the last valid view is kept)"
    )]
    TooFast {
        /// The sustained rate allowed.
        per_s: u32,
        /// How long until the next update is accepted.
        retry_after_ms: u32,
    },
    /// A tier table, grid or builder setting that does not make sense.
    ///
    /// To fix: what the message says about the named setting.
    #[error("{field}: {why}")]
    BadSetting {
        /// The setting (`tiers[2].min_px`, `grid.cell_m`).
        field: String,
        /// What is wrong and what to use.
        why: String,
    },
    /// An asset's level-of-detail override names a joint its skeleton lacks.
    ///
    /// To fix: use the skeleton's joint names (`rigstream asset inspect` lists them).
    #[error(
        "lod_sets[{tier}] names joint \"{name}\", which the skeleton lacks; use the skeleton's joint names"
    )]
    UnknownJoint {
        /// The tier whose set names it.
        tier: usize,
        /// The name given.
        name: String,
    },
    /// A clip could not be sampled on the skeleton it was given with.
    ///
    /// To fix: pass the clips imported with that skeleton.
    #[error("clip {clip} does not fit the skeleton: {source}; pass the asset's own clips")]
    Clip {
        /// The clip's index in the list given.
        clip: usize,
        /// What the animation core said.
        source: rigstream_anim::AnimError,
    },
    /// A budget candidate names an asset the cost table does not hold.
    ///
    /// To fix: give one [`crate::AssetCosts`] per asset index the grid's bodies use.
    #[error("character {id} names asset {asset}, but the cost table holds {assets}; add its costs")]
    UnknownAsset {
        /// The character.
        id: u32,
        /// The asset index it names.
        asset: u16,
        /// How many assets the table holds.
        assets: usize,
    },
}
