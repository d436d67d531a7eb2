//! A uniform grid over the ground (x, z) of character bounding spheres ([`Grid`]), rebuilt
//! each tick in O(n) by a counting sort, and the frustum query that visits only the cells a
//! viewer's frustum (grown by a margin) can touch.

use rigstream_anim::glam::{Vec2, Vec3};

use crate::ViewError;
use crate::frustum::{Frustum, Visibility};

/// The most cells along either axis: a scene far wider than its crowd gets coarser cells
/// rather than a grid that costs more to clear than its bodies do to sort.
pub const MAX_CELLS_PER_AXIS: usize = 1024;

/// A character's bounding sphere, as the grid holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// The character's id in the world.
    pub id: u32,
    /// Its asset's index in the caller's cost and level-of-detail tables.
    pub asset: u16,
    /// The sphere's centre in world metres.
    pub centre: Vec3,
    /// The sphere's radius in metres.
    pub radius: f32,
}

/// A character a frustum query found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    /// The character's id.
    pub id: u32,
    /// Its asset index.
    pub asset: u16,
    /// Distance from the eye to the sphere's centre, in metres.
    pub distance: f32,
    /// The sphere's radius.
    pub radius: f32,
    /// In the frustum, or only near it.
    pub visibility: Visibility,
}

/// Bodies bucketed by ground cell: `bodies[starts[c]..starts[c + 1]]` lie in cell `c`
/// (row-major, x fastest).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// The cell size asked for.
    cell_m: f32,
    /// The cell size in use (larger when [`MAX_CELLS_PER_AXIS`] or the body count caps it).
    cell: f32,
    /// The grid's lowest x and z.
    origin: Vec2,
    /// Cells along x and z.
    nx: usize,
    nz: usize,
    /// Prefix sums of the cell counts (`nx * nz + 1` entries).
    starts: Vec<u32>,
    /// The bodies, sorted by cell.
    bodies: Vec<Body>,
    /// Each input body's cell, reused between rebuilds.
    cell_of: Vec<u32>,
    /// The lowest and highest sphere centre heights.
    y_lo: f32,
    y_hi: f32,
    /// The largest radius.
    max_radius: f32,
}

impl Grid {
    /// An empty grid of `cell_m`-metre cells.
    ///
    /// # Errors
    /// [`ViewError::BadSetting`] unless `cell_m` is finite and above 0.
    pub fn new(cell_m: f32) -> Result<Self, ViewError> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(ViewError::BadSetting {
                field: "grid.cell_m".into(),
                why: format!(
                    "{cell_m} is not a size; use a finite cell size above 0 (8 m suits crowds)"
                ),
            });
        }
        Ok(Self {
            cell_m,
            cell: cell_m,
            origin: Vec2::ZERO,
            nx: 0,
            nz: 0,
            starts: vec![0],
            bodies: Vec::new(),
            cell_of: Vec::new(),
            y_lo: 0.0,
            y_hi: 0.0,
            max_radius: 0.0,
        })
    }

    /// The bodies, sorted by cell.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// The number of bodies held.
    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    /// Whether the grid holds no body.
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// The largest radius held (the far distance of a query depends on it).
    pub fn max_radius(&self) -> f32 {
        self.max_radius
    }

    /// The cell size in use.
    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    /// Replaces the bodies with `bodies`: bounds, then a counting sort by cell, O(n + cells)
    /// with no allocation once the buffers have grown. Bodies with a non-finite centre or
    /// radius are left out (no frustum could classify them).
    pub fn rebuild(&mut self, bodies: &[Body]) {
        let ok = |b: &Body| b.centre.is_finite() && b.radius.is_finite() && b.radius >= 0.0;
        self.measure(bodies.iter().filter(|b| ok(b)));
        let cells = self.nx * self.nz;
        self.starts.clear();
        self.starts.resize(cells + 1, 0);
        self.cell_of.clear();
        for b in bodies {
            let c = if ok(b) {
                self.cell_index(b.centre)
            } else {
                u32::MAX
            };
            self.cell_of.push(c);
            if c != u32::MAX {
                self.starts[c as usize + 1] += 1;
            }
        }
        for c in 0..cells {
            self.starts[c + 1] += self.starts[c];
        }
        let n = self.starts[cells] as usize;
        self.bodies.clear();
        self.bodies.resize(
            n,
            Body {
                id: 0,
                asset: 0,
                centre: Vec3::ZERO,
                radius: 0.0,
            },
        );
        // Scatter with a running cursor per cell (starts[c] moves to the cell's end), then
        // shift the cursors back: starts[c] is again where cell c begins.
        for (b, &c) in bodies.iter().zip(&self.cell_of) {
            if c != u32::MAX {
                let slot = &mut self.starts[c as usize];
                self.bodies[*slot as usize] = *b;
                *slot += 1;
            }
        }
        for c in (1..=cells).rev() {
            self.starts[c] = self.starts[c - 1];
        }
        self.starts[0] = 0;
    }

    /// The bounds, the cell size and the cell counts for the bodies about to be sorted.
    fn measure<'a>(&mut self, bodies: impl Iterator<Item = &'a Body>) {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        let (mut y_lo, mut y_hi, mut max_r, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0f32, 0);
        for b in bodies {
            let p = Vec2::new(b.centre.x, b.centre.z);
            lo = lo.min(p);
            hi = hi.max(p);
            y_lo = y_lo.min(b.centre.y);
            y_hi = y_hi.max(b.centre.y);
            max_r = max_r.max(b.radius);
            n += 1;
        }
        if n == 0 {
            (lo, hi, y_lo, y_hi) = (Vec2::ZERO, Vec2::ZERO, 0.0, 0.0);
        }
        let extent = (hi - lo).max(Vec2::splat(f32::MIN_POSITIVE));
        // No more cells than about four per body, nor than MAX_CELLS_PER_AXIS a side.
        let by_count = (extent.x * extent.y / (4 * n).max(64) as f32).sqrt();
        let by_axis = extent.max_element() / (MAX_CELLS_PER_AXIS - 1) as f32;
        self.cell = self.cell_m.max(by_count).max(by_axis);
        self.origin = lo;
        self.nx = (extent.x / self.cell) as usize + 1;
        self.nz = (extent.y / self.cell) as usize + 1;
        (self.y_lo, self.y_hi, self.max_radius) = (y_lo, y_hi, max_r);
    }

    /// The cell holding ground point `p` (clamped into the grid).
    #[inline]
    fn cell_index(&self, p: Vec3) -> u32 {
        let (ix, iz) = self.cell_coords(Vec2::new(p.x, p.z));
        (iz * self.nx + ix) as u32
    }

    /// Column and row of ground point `p`, clamped into the grid.
    #[inline]
    fn cell_coords(&self, p: Vec2) -> (usize, usize) {
        let q = (p - self.origin) / self.cell;
        let ix = (q.x.max(0.0) as usize).min(self.nx.saturating_sub(1));
        let iz = (q.y.max(0.0) as usize).min(self.nz.saturating_sub(1));
        (ix, iz)
    }

    /// Appends to `out` every body inside `frustum` or within `margin_m` of it, each once.
    /// Visits only the cells in the frustum's ground rectangle (grown by the margin and the
    /// largest radius) whose box the frustum's planes may touch, so the cost follows what
    /// the frustum holds, not the crowd.
    pub fn query(&self, frustum: &Frustum, margin_m: f32, out: &mut Vec<Seen>) {
        if self.bodies.is_empty() {
            return;
        }
        let grow = margin_m + self.max_radius;
        let (lo, hi) = frustum.xz_bounds(grow);
        let grid_hi = self.origin + Vec2::new(self.nx as f32, self.nz as f32) * self.cell;
        if hi.x < self.origin.x || hi.y < self.origin.y || lo.x > grid_hi.x || lo.y > grid_hi.y {
            return;
        }
        let (x0, z0) = self.cell_coords(lo);
        let (x1, z1) = self.cell_coords(hi);
        let eye = frustum.eye();
        for iz in z0..=z1 {
            for ix in x0..=x1 {
                let min = self.origin + Vec2::new(ix as f32, iz as f32) * self.cell;
                let max = min + Vec2::splat(self.cell);
                let bmin = Vec3::new(min.x, self.y_lo, min.y);
                let bmax = Vec3::new(max.x, self.y_hi, max.y);
                if !frustum.may_touch_box(bmin, bmax, grow) {
                    continue;
                }
                let c = iz * self.nx + ix;
                let span = self.starts[c] as usize..self.starts[c + 1] as usize;
                for b in &self.bodies[span] {
                    let visibility = frustum.classify(b.centre, b.radius, margin_m);
                    if visibility != Visibility::Outside {
                        out.push(Seen {
                            id: b.id,
                            asset: b.asset,
                            distance: b.centre.distance(eye),
                            radius: b.radius,
                            visibility,
                        });
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use rigstream_anim::glam::Quat;

    use super::*;
    use crate::Camera;

    fn bodies(seed: u64, n: usize, side: f32) -> Vec<Body> {
        let mut s = seed;
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|i| Body {
                id: i as u32 * 3 + 1,
                asset: (i % 3) as u16,
                centre: Vec3::new(
                    next() * side - side / 2.0,
                    next() * 2.0,
                    next() * side - side / 2.0,
                ),
                radius: 0.2 + next() * 2.0,
            })
            .collect()
    }

    fn brute(bodies: &[Body], f: &Frustum, margin: f32) -> Vec<(u32, Visibility)> {
        let mut v: Vec<_> = bodies
            .iter()
            .map(|b| (b.id, f.classify(b.centre, b.radius, margin)))
            .filter(|(_, vis)| *vis != Visibility::Outside)
            .collect();
        v.sort_by_key(|e| e.0);
        v
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn a_query_finds_exactly_what_brute_force_finds(
            seed in any::<u64>(), n in 0usize..600, cell in 1.0f32..30.0,
            x in -120.0f32..120.0, z in -120.0f32..120.0, y in 0.5f32..30.0,
            yaw in -3.2f32..3.2, pitch in -1.5f32..0.5, fov in 20.0f32..120.0,
            far in 5.0f32..300.0, margin in 0.0f32..10.0,
        ) {
            let bodies = bodies(seed, n, 200.0);
            let mut grid = Grid::new(cell).unwrap();
            grid.rebuild(&bodies);
            prop_assert_eq!(grid.len(), n);
            let camera = Camera {
                position: Vec3::new(x, y, z),
                orientation: Quat::from_rotation_y(yaw) * Quat::from_rotation_x(pitch),
                vfov_rad: fov.to_radians(),
                viewport_height_px: 1080,
                viewport_width_px: None,
            };
            let f = Frustum::new(&camera, far);
            let mut got = Vec::new();
            grid.query(&f, margin, &mut got);
            let mut got: Vec<_> = got.iter().map(|s| (s.id, s.visibility)).collect();
            got.sort_by_key(|e| e.0);
            prop_assert_eq!(got, brute(&bodies, &f, margin));
        }
    }

    #[test]
    fn rebuilding_sorts_by_cell_and_keeps_every_body() {
        let bodies = bodies(7, 1000, 200.0);
        let mut grid = Grid::new(8.0).unwrap();
        grid.rebuild(&bodies);
        grid.rebuild(&bodies[..500]);
        assert_eq!(grid.len(), 500);
        let mut ids: Vec<_> = grid.bodies().iter().map(|b| b.id).collect();
        ids.sort_unstable();
        let mut want: Vec<_> = bodies[..500].iter().map(|b| b.id).collect();
        want.sort_unstable();
        assert_eq!(ids, want);
        for w in grid.bodies().windows(2) {
            assert!(grid.cell_index(w[0].centre) <= grid.cell_index(w[1].centre));
        }
    }

    #[test]
    fn non_finite_bodies_are_left_out_and_bad_cells_refused() {
        let mut b = bodies(1, 3, 10.0);
        b[1].centre.x = f32::NAN;
        let mut grid = Grid::new(8.0).unwrap();
        grid.rebuild(&b);
        assert_eq!(grid.len(), 2);
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(
                Grid::new(bad)
                    .unwrap_err()
                    .to_string()
                    .starts_with("grid.cell_m")
            );
        }
        grid.rebuild(&[]);
        assert!(grid.is_empty());
    }
}
