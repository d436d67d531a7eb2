//! A ground to stand characters on: a checkerboard of square cells in the plane y = 0,
//! built as an ordinary asset (one joint, two rigid meshes, a light and a dark grey
//! material), so it uploads and draws like any character and needs no pipeline of its own.

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{MeshPrimitive, Skeleton, Transform};
use rigstream_assets::{Asset, AssetFormat, Material, MeshInstance};

use crate::{AssetHandle, Instance};

/// The checkerboard's size: `cells` × `cells` squares of side `cell` metres, centred on the
/// origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// Squares along each side.
    pub cells: u32,
    /// Side of one square, metres.
    pub cell: f32,
}

impl Default for Ground {
    /// 40 × 40 squares of 1 m: a 40 m floor, wide enough for every example but the crowd.
    fn default() -> Self {
        Self {
            cells: 40,
            cell: 1.0,
        }
    }
}

impl Ground {
    /// A ground whose cells are about a tenth of `extent` (rounded to 1, 2 or 5 × a power
    /// of ten metres) and which reaches past `extent` on every side of the origin.
    pub fn covering(extent: f32) -> Self {
        let extent = if extent.is_finite() {
            extent.max(1.0)
        } else {
            1.0
        };
        let rough = extent / 10.0;
        let decade = 10f32.powf(rough.log10().floor());
        let cell = [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * decade)
            .find(|c| *c >= rough)
            .unwrap_or(10.0 * decade);
        let cells = ((4.0 * extent / cell).ceil() as u32).clamp(2, 400);
        Self {
            cells: cells + cells % 2,
            cell,
        }
    }

    /// The ground as an asset: joint `ground`, the light squares then the dark ones.
    pub fn asset(&self) -> Asset {
        let half = self.cells as f32 * self.cell * 0.5;
        let mut light = MeshPrimitive::default();
        let mut dark = MeshPrimitive::default();
        for i in 0..self.cells {
            for k in 0..self.cells {
                let x0 = -half + i as f32 * self.cell;
                let z0 = -half + k as f32 * self.cell;
                let p = if (i + k) % 2 == 0 {
                    &mut light
                } else {
                    &mut dark
                };
                square(p, x0, z0, self.cell);
            }
        }
        let grey = |v: f32, name: &str| Material {
            name: Some(name.into()),
            base_color: [v, v, v, 1.0],
            base_color_texture: None,
            double_sided: true,
        };
        let instance = |primitive, i| MeshInstance {
            joint: 0,
            mesh_index: i,
            mesh_name: Some("ground".into()),
            primitive_index: 0,
            skin: None,
            morph_slot: None,
            primitive,
            material: Some(i),
        };
        let skeleton = Skeleton::new(
            vec!["ground".into()],
            vec![rigstream_anim::NO_PARENT],
            vec![Transform::IDENTITY],
        )
        .expect("one root joint at identity is a valid skeleton");
        Asset {
            name: "ground".into(),
            format: AssetFormat::Gltf,
            skeleton,
            source_index: vec![0],
            end_site: vec![false],
            skins: Vec::new(),
            meshes: vec![instance(light, 0), instance(dark, 1)],
            clips: Vec::new(),
            unit_scale: 1.0,
            morph_target_names: Vec::new(),
            materials: vec![grey(0.42, "ground light"), grey(0.25, "ground dark")],
            images: Vec::new(),
        }
    }

    /// The uploaded ground as an instance at height `y`.
    pub fn instance(handle: AssetHandle, y: f32) -> Instance {
        Instance {
            asset: handle,
            joints: vec![Affine3A::from_translation(Vec3::new(0.0, y, 0.0))],
            morph_weights: Vec::new(),
        }
    }
}

/// Appends one square of the plane y = 0 (two triangles, counter-clockwise seen from +Y).
fn square(p: &mut MeshPrimitive, x0: f32, z0: f32, side: f32) {
    let base = p.positions.len() as u32;
    p.positions.extend([
        Vec3::new(x0, 0.0, z0),
        Vec3::new(x0, 0.0, z0 + side),
        Vec3::new(x0 + side, 0.0, z0 + side),
        Vec3::new(x0 + side, 0.0, z0),
    ]);
    p.normals.get_or_insert_with(Vec::new).extend([Vec3::Y; 4]);
    p.indices
        .get_or_insert_with(Vec::new)
        .extend([0, 1, 2, 0, 2, 3].map(|i| base + i));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ground_covers_its_extent_with_round_cells() {
        for (extent, cell) in [(4.0, 0.5), (30.0, 5.0), (0.2, 0.1), (600.0, 100.0)] {
            let g = Ground::covering(extent);
            assert!((g.cell - cell).abs() < 1e-4, "{extent}: {g:?}");
            assert!(g.cells as f32 * g.cell * 0.5 >= extent, "{extent}: {g:?}");
            assert_eq!(g.cells % 2, 0);
        }
    }

    #[test]
    fn the_ground_asset_is_two_checkered_meshes_facing_up() {
        let a = Ground {
            cells: 4,
            cell: 2.0,
        }
        .asset();
        assert_eq!(a.meshes.len(), 2);
        for m in &a.meshes {
            let p = &m.primitive;
            p.validate().unwrap();
            assert_eq!(p.vertex_count(), 8 * 4);
            assert!(p.positions.iter().all(|v| v.y == 0.0 && v.x.abs() <= 4.0));
            let (i, pos) = (p.indices.as_ref().unwrap(), &p.positions);
            let n = (pos[i[1] as usize] - pos[i[0] as usize])
                .cross(pos[i[2] as usize] - pos[i[0] as usize]);
            assert!(n.y > 0.0, "counter-clockwise seen from above");
        }
    }
}
