//! What a cluster role adds to the service: `rigstream serve` runs without one; `rigstream
//! sim` and `rigstream edge` (`rigstream-cluster`) pass theirs to [`crate::serve_as`].

use std::sync::Arc;

use crate::app::App;
use crate::error::Result;
use crate::scene::SceneHandle;
use crate::store::SceneRow;

/// A cluster role's part in the service.
pub trait Role: Send + Sync + std::fmt::Debug + 'static {
    /// `Some`: the scene runs in another process, and this is the handle that reaches it
    /// (an edge); `None`: the scene runs here (a sim).
    ///
    /// # Errors
    /// The handle cannot be made.
    fn remote_scene(&self, row: &SceneRow) -> Option<Result<Arc<SceneHandle>>>;

    /// Whether every scene runs in another process (an edge): no leases are looked at.
    fn scenes_are_remote(&self) -> bool;

    /// Called once the app is open and its stored scenes are restored: the role starts its
    /// own tasks (on the current runtime).
    fn started(&self, app: &Arc<App>);

    /// Why the role cannot serve now (its message bus is unreachable), if so: `/readyz`
    /// answers 503 with it.
    fn not_ready(&self) -> Option<String>;
}
