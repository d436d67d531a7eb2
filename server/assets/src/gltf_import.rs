//! glTF 2.0 import (`.glb`, and `.gltf` with `data:` URIs or buffers beside the file).
//!
//! The `gltf` crate parses and validates the JSON; this module resolves buffers itself (GLB
//! chunk, `data:` URI, or a file strictly inside the asset folder), checks every accessor's
//! byte range and type before reading it, caps every count, and runs the whole import under
//! `catch_unwind` so a parser bug on hostile input becomes [`AssetError::ParserPanic`].
//!
//! Every node becomes a skeleton joint (parents first), so FK handles animated non-joint
//! nodes and the ancestors of skin joints uniformly; skins index into that skeleton.

use std::path::{Component, Path};

use base64::Engine;
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;
use gltf::animation::{Interpolation as GltfInterp, Property};
use rigstream_anim::glam::{Mat4, Quat, Vec2, Vec3, Vec4};
use rigstream_anim::{
    Clip, Influences, Interpolation, MAX_JOINTS, MeshPrimitive, MorphTarget, NO_PARENT, Skeleton,
    Skin, Track, Transform,
};

use crate::asset::{ImageData, Material};
use crate::{Asset, AssetError, AssetFormat, Limits, MeshInstance};

/// Where external buffers may be read from.
#[derive(Debug, Clone, Copy)]
pub enum BufferSource<'a> {
    /// Only the GLB chunk and `data:` URIs.
    EmbeddedOnly,
    /// Also files under this folder (relative URIs without `..`).
    Folder(&'a Path),
}

/// Imports a glTF or GLB from bytes. `name` is used in errors.
///
/// # Errors
/// Any [`AssetError`]; never panics (a panic inside the parser is caught and reported).
pub fn import_gltf(
    name: &str,
    bytes: &[u8],
    buffers: BufferSource<'_>,
    limits: &Limits,
) -> Result<Asset, AssetError> {
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Importer::new(name, limits).run(bytes, buffers)
    }));
    match result {
        Ok(r) => r,
        Err(p) => Err(AssetError::ParserPanic {
            file: name.into(),
            detail: p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into()),
        }),
    }
}

struct Importer<'l> {
    file: String,
    limits: &'l Limits,
    decoded: u64,
}

impl<'l> Importer<'l> {
    fn new(name: &str, limits: &'l Limits) -> Self {
        Self {
            file: name.to_string(),
            limits,
            decoded: 0,
        }
    }

    fn too_large(&self, what: &'static str, limit: u64, got: u64) -> AssetError {
        AssetError::TooLarge {
            file: self.file.clone(),
            what,
            limit,
            got,
        }
    }

    fn gltf_err(&self, detail: impl Into<String>) -> AssetError {
        let detail = detail.into();
        AssetError::Gltf {
            file: self.file.clone(),
            detail: if detail.starts_with("invalid glTF") {
                detail
            } else {
                format!("invalid glTF: {detail}")
            },
        }
    }

    fn anim(&self, source: rigstream_anim::AnimError) -> AssetError {
        AssetError::Anim {
            file: self.file.clone(),
            source,
        }
    }

    fn run(mut self, bytes: &[u8], source: BufferSource<'_>) -> Result<Asset, AssetError> {
        // Stage 1: container and JSON.
        if bytes.len() as u64 > self.limits.max_file_bytes {
            return Err(self.too_large(
                "file size",
                self.limits.max_file_bytes,
                bytes.len() as u64,
            ));
        }
        check_glb_header(bytes).map_err(|d| self.gltf_err(d))?;
        // Parse, check what the gltf crate's own validator dereferences unchecked, then
        // validate (its validator indexes attribute accessors without a bounds check: found by
        // the import_gltf fuzzer).
        let raw = gltf::Gltf::from_slice_without_validation(bytes)
            .map_err(|e| self.gltf_err(e.to_string()))?;
        check_attribute_indices(raw.document.as_json()).map_err(|d| self.gltf_err(d))?;
        let blob = raw.blob;
        let document = gltf::Document::from_json(raw.document.into_json())
            .map_err(|e| self.gltf_err(e.to_string()))?;
        let gltf = gltf::Gltf { document, blob };
        let doc = &gltf.document;
        check_enums(doc).map_err(|d| self.gltf_err(d))?;
        // Stage 2: buffers.
        let buffers = self.load_buffers(doc, gltf.blob.as_deref(), source)?;
        // Stage 3: every accessor's range and the forest of nodes.
        for acc in doc.accessors() {
            self.check_accessor(&acc, &buffers)?;
        }
        let (order, parent_of) = self.node_order(doc)?;
        let mut joint_of_node = vec![0u16; doc.nodes().len()];
        for (j, &n) in order.iter().enumerate() {
            joint_of_node[n] = j as u16;
        }
        // Stage 4: skeleton with morph slots.
        let nodes: Vec<gltf::Node<'_>> = doc.nodes().collect();
        let names = order
            .iter()
            .map(|&n| {
                nodes[n]
                    .name()
                    .map(str::to_string)
                    .unwrap_or_else(|| format!("node{n}"))
            })
            .collect();
        let parents = order
            .iter()
            .map(|&n| parent_of[n].map(|p| joint_of_node[p]).unwrap_or(NO_PARENT))
            .collect();
        let rest = order
            .iter()
            .map(|&n| {
                let (t, r, s) = nodes[n].transform().decomposed();
                Transform {
                    translation: Vec3::from(t),
                    rotation: Quat::from_array(r).normalize(),
                    scale: Vec3::from(s),
                }
            })
            .collect();
        let skeleton = Skeleton::new(names, parents, rest).map_err(|e| self.anim(e))?;
        let mut slots = Vec::new();
        let mut slot_of_node = vec![None; nodes.len()];
        let mut morph_target_names = Vec::new();
        for &n in &order {
            let Some(mesh) = nodes[n].mesh() else {
                continue;
            };
            let count = mesh
                .primitives()
                .map(|p| p.morph_targets().len())
                .max()
                .unwrap_or(0);
            if count == 0 {
                continue;
            }
            if count as u64 > self.limits.max_morph_targets {
                return Err(self.too_large(
                    "morph targets",
                    self.limits.max_morph_targets,
                    count as u64,
                ));
            }
            let mut defaults = nodes[n]
                .weights()
                .or_else(|| mesh.weights())
                .map(<[f32]>::to_vec)
                .unwrap_or_default();
            defaults.resize(count, 0.0);
            slot_of_node[n] = Some(slots.len());
            slots.push((joint_of_node[n], defaults));
            morph_target_names.push(target_names(&mesh, count));
        }
        let skeleton = skeleton.with_morph_slots(slots).map_err(|e| self.anim(e))?;
        // Stage 5: skins.
        let mut skins = Vec::new();
        for skin in doc.skins() {
            let joints: Vec<u16> = skin.joints().map(|j| joint_of_node[j.index()]).collect();
            if joints.len() > MAX_JOINTS {
                return Err(self.too_large("skin joints", MAX_JOINTS as u64, joints.len() as u64));
            }
            let inverse_bind = match skin.inverse_bind_matrices() {
                Some(acc) => {
                    self.expect(
                        &acc,
                        &[Dimensions::Mat4],
                        &[DataType::F32],
                        "inverse bind matrices",
                    )?;
                    let reader = skin.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
                    reader
                        .read_inverse_bind_matrices()
                        .map(|it| it.map(|m| Mat4::from_cols_array_2d(&m)).collect())
                        .unwrap_or_default()
                }
                None => vec![Mat4::IDENTITY; joints.len()],
            };
            let skin = Skin {
                name: skin.name().map(str::to_string),
                joints,
                inverse_bind,
            };
            skin.validate(&skeleton).map_err(|e| self.anim(e))?;
            skins.push(skin);
        }
        // Stage 6: meshes placed on nodes.
        let mut meshes = Vec::new();
        for &n in &order {
            let node = &nodes[n];
            let Some(mesh) = node.mesh() else { continue };
            for prim in mesh.primitives() {
                if meshes.len() as u64 >= self.limits.max_mesh_instances {
                    return Err(self.too_large(
                        "mesh primitive instances",
                        self.limits.max_mesh_instances,
                        meshes.len() as u64 + 1,
                    ));
                }
                let skin = node.skin().map(|s| s.index());
                let skin_joints = skin.map(|s| skins[s].joints.len());
                let primitive = self.read_primitive(&prim, &buffers, skin_joints)?;
                let skin = skin.filter(|_| primitive.influences.is_some());
                meshes.push(MeshInstance {
                    joint: joint_of_node[n],
                    mesh_index: mesh.index(),
                    mesh_name: mesh.name().map(str::to_string),
                    primitive_index: prim.index(),
                    skin,
                    morph_slot: slot_of_node[n],
                    primitive,
                    material: prim.material().index(),
                });
            }
        }
        // Stage 7: animations.
        let animations: Vec<_> = doc.animations().collect();
        if animations.len() as u64 > self.limits.max_clips {
            return Err(self.too_large(
                "animations",
                self.limits.max_clips,
                animations.len() as u64,
            ));
        }
        let mut clips = Vec::new();
        for anim in animations {
            clips.push(self.read_clip(
                &anim,
                &buffers,
                &joint_of_node,
                &slot_of_node,
                &skeleton,
            )?);
        }
        // Stage 8: materials' base colour and the images they sample.
        let (materials, images) = self.read_materials(doc, &buffers, source)?;
        Ok(Asset {
            name: self.file.clone(),
            format: AssetFormat::Gltf,
            source_index: order,
            end_site: vec![false; skeleton.joint_count()],
            skeleton,
            skins,
            meshes,
            clips,
            unit_scale: 1.0,
            morph_target_names,
            materials,
            images,
        })
    }

    /// Base colour of every material, with the images that base-colour textures use (other
    /// images are not read).
    fn read_materials(
        &mut self,
        doc: &gltf::Document,
        buffers: &[Vec<u8>],
        source: BufferSource<'_>,
    ) -> Result<(Vec<Material>, Vec<ImageData>), AssetError> {
        let mut images = Vec::new();
        let mut image_of = vec![None; doc.images().len()];
        let mut materials = Vec::new();
        for m in doc.materials() {
            let pbr = m.pbr_metallic_roughness();
            let mut texture = None;
            if let Some(info) = pbr.base_color_texture() {
                let image = info.texture().source();
                let i = image.index();
                if image_of[i].is_none() {
                    let data = self.read_image(&image, buffers, source)?;
                    image_of[i] = Some(images.len());
                    images.push(data);
                }
                texture = image_of[i];
            }
            materials.push(Material {
                name: m.name().map(str::to_string),
                base_color: pbr.base_color_factor(),
                base_color_texture: texture,
                double_sided: m.double_sided(),
            });
        }
        Ok((materials, images))
    }

    fn read_image(
        &mut self,
        image: &gltf::Image<'_>,
        buffers: &[Vec<u8>],
        source: BufferSource<'_>,
    ) -> Result<ImageData, AssetError> {
        let (bytes, mime) = match image.source() {
            gltf::image::Source::View { view, mime_type } => {
                let buffer = buffers.get(view.buffer().index()).ok_or_else(|| {
                    self.gltf_err(format!("image {} names a missing buffer", image.index()))
                })?;
                let (start, len) = (view.offset(), view.length());
                let bytes = start
                    .checked_add(len)
                    .and_then(|end| buffer.get(start..end))
                    .ok_or_else(|| {
                        self.gltf_err(format!(
                            "image {}'s buffer view runs past its buffer",
                            image.index()
                        ))
                    })?;
                (bytes.to_vec(), Some(mime_type.to_owned()))
            }
            gltf::image::Source::Uri { uri, mime_type } => {
                (self.read_uri(uri, source)?, mime_type.map(str::to_owned))
            }
        };
        self.count_decoded(bytes.len() as u64)?;
        let sniffed = if bytes.starts_with(b"\x89PNG") {
            "image/png"
        } else if bytes.starts_with(&[0xff, 0xd8]) {
            "image/jpeg"
        } else {
            return Err(self.gltf_err(format!(
                "image {} is neither PNG nor JPEG (declared {})",
                image.index(),
                mime.as_deref().unwrap_or("no type")
            )));
        };
        Ok(ImageData {
            mime: sniffed.to_owned(),
            bytes,
        })
    }

    fn load_buffers(
        &mut self,
        doc: &gltf::Document,
        blob: Option<&[u8]>,
        source: BufferSource<'_>,
    ) -> Result<Vec<Vec<u8>>, AssetError> {
        let mut out = Vec::new();
        for buffer in doc.buffers() {
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => blob
                    .ok_or_else(|| {
                        self.gltf_err("buffer refers to the GLB BIN chunk, which is missing")
                    })?
                    .to_vec(),
                gltf::buffer::Source::Uri(uri) => self.read_uri(uri, source)?,
            };
            if (data.len() as u64) < buffer.length() as u64 {
                return Err(self.gltf_err(format!(
                    "buffer {} declares {} bytes but has {}",
                    buffer.index(),
                    buffer.length(),
                    data.len()
                )));
            }
            self.decoded += data.len() as u64;
            out.push(data);
        }
        Ok(out)
    }

    fn read_uri(&self, uri: &str, source: BufferSource<'_>) -> Result<Vec<u8>, AssetError> {
        let refuse = |reason| AssetError::BadUri {
            file: self.file.clone(),
            uri: uri.chars().take(80).collect(),
            reason,
        };
        if let Some(rest) = uri.strip_prefix("data:") {
            let (meta, payload) = rest
                .split_once(',')
                .ok_or_else(|| refuse("malformed data URI"))?;
            if !meta.ends_with(";base64") {
                return Err(refuse("data URI is not base64"));
            }
            if payload.len() as u64 / 4 * 3 > self.limits.max_file_bytes {
                return Err(refuse("data URI larger than the file size limit"));
            }
            return base64::engine::general_purpose::STANDARD
                .decode(payload)
                .map_err(|_| refuse("data URI is not valid base64"));
        }
        if uri.contains(':') {
            return Err(refuse(
                "only data: URIs and relative paths are allowed (no file:// or other schemes)",
            ));
        }
        let decoded = percent_encoding::percent_decode_str(uri)
            .decode_utf8()
            .map_err(|_| refuse("percent-encoding does not decode to UTF-8"))?;
        let rel = Path::new(decoded.as_ref());
        if rel.is_absolute() || decoded.starts_with('/') || decoded.starts_with('\\') {
            return Err(refuse("absolute paths are refused"));
        }
        if rel
            .components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
            || decoded.contains('\\')
        {
            return Err(refuse("paths must stay inside the asset folder (no `..`)"));
        }
        let BufferSource::Folder(root) = source else {
            return Err(refuse(
                "external buffers are not allowed here; embed the buffer",
            ));
        };
        let path = root.join(rel);
        let meta = std::fs::metadata(&path).map_err(|e| AssetError::Io {
            file: format!("{} (buffer {})", self.file, path.display()),
            source: e,
        })?;
        if meta.len() > self.limits.max_file_bytes {
            return Err(self.too_large(
                "external buffer size",
                self.limits.max_file_bytes,
                meta.len(),
            ));
        }
        std::fs::read(&path).map_err(|e| AssetError::Io {
            file: format!("{} (buffer {})", self.file, path.display()),
            source: e,
        })
    }

    fn check_accessor(
        &self,
        acc: &gltf::Accessor<'_>,
        buffers: &[Vec<u8>],
    ) -> Result<(), AssetError> {
        let bad = |detail: String| AssetError::BadAccessor {
            file: self.file.clone(),
            accessor: acc.index(),
            detail,
        };
        let count = acc.count() as u64;
        if count > self.limits.max_accessor_elements {
            return Err(self.too_large(
                "accessor element count",
                self.limits.max_accessor_elements,
                count,
            ));
        }
        let elem = acc.size() as u64;
        let range_ok = |view: &gltf::buffer::View<'_>, offset: u64, count: u64, elem: u64| {
            let data = &buffers[view.buffer().index()];
            let view_end = view.offset() as u64 + view.length() as u64;
            if view_end > data.len() as u64 {
                return Err(bad(format!(
                    "buffer view {} ends at byte {view_end}, past its buffer of {} bytes",
                    view.index(),
                    data.len()
                )));
            }
            if count == 0 {
                return Ok(());
            }
            let stride = view.stride().map(|s| s as u64).unwrap_or(elem);
            if stride < elem {
                // The spec requires byteStride ≥ the element size; the gltf crate asserts it
                // (found by the import_gltf fuzzer).
                return Err(bad(format!(
                    "buffer view {} has byteStride {stride}, smaller than its {elem}-byte elements",
                    view.index()
                )));
            }
            let end = offset + stride * (count - 1) + elem;
            if end > view.length() as u64 {
                return Err(bad(format!(
                    "reads {count} elements up to byte {end}, past the end of buffer view {} ({} bytes)",
                    view.index(),
                    view.length()
                )));
            }
            Ok(())
        };
        if let Some(view) = acc.view() {
            range_ok(&view, acc.offset() as u64, count, elem)?;
        }
        if let Some(sparse) = acc.sparse() {
            let n = sparse.count() as u64;
            if n > count {
                return Err(bad(format!(
                    "sparse count {n} exceeds the accessor count {count}"
                )));
            }
            let idx = sparse.indices();
            let isize = match idx.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            range_ok(&idx.view(), idx.offset() as u64, n, isize)?;
            let vals = sparse.values();
            range_ok(&vals.view(), vals.offset() as u64, n, elem)?;
            // Indices must be in range, or the reader would write out of bounds.
            let data = &buffers[idx.view().buffer().index()];
            let base = idx.view().offset() + idx.offset();
            for i in 0..n as usize {
                let at = base + i * isize as usize;
                let v = match isize {
                    1 => data[at] as u64,
                    2 => u16::from_le_bytes([data[at], data[at + 1]]) as u64,
                    _ => u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])
                        as u64,
                };
                if v >= count {
                    return Err(bad(format!(
                        "sparse index {v} is past the accessor count {count}"
                    )));
                }
            }
        }
        Ok(())
    }

    fn expect(
        &self,
        acc: &gltf::Accessor<'_>,
        dims: &[Dimensions],
        types: &[DataType],
        what: &str,
    ) -> Result<(), AssetError> {
        if !dims.contains(&acc.dimensions()) || !types.contains(&acc.data_type()) {
            return Err(AssetError::BadAccessor {
                file: self.file.clone(),
                accessor: acc.index(),
                detail: format!(
                    "{what} must be {dims:?} of {types:?}, found {:?} of {:?}",
                    acc.dimensions(),
                    acc.data_type()
                ),
            });
        }
        Ok(())
    }

    fn count_decoded(&mut self, bytes: u64) -> Result<(), AssetError> {
        self.decoded += bytes;
        if self.decoded > self.limits.max_decoded_bytes {
            return Err(self.too_large(
                "decoded data bytes",
                self.limits.max_decoded_bytes,
                self.decoded,
            ));
        }
        Ok(())
    }

    fn node_order(
        &self,
        doc: &gltf::Document,
    ) -> Result<(Vec<usize>, Vec<Option<usize>>), AssetError> {
        let n = doc.nodes().len();
        if n > MAX_JOINTS {
            return Err(self.too_large("node count", MAX_JOINTS as u64, n as u64));
        }
        let mut parent_of = vec![None; n];
        for node in doc.nodes() {
            for child in node.children() {
                if parent_of[child.index()].is_some() || child.index() == node.index() {
                    return Err(AssetError::Hierarchy {
                        file: self.file.clone(),
                        detail: format!("node {} has more than one parent", child.index()),
                    });
                }
                parent_of[child.index()] = Some(node.index());
            }
        }
        let nodes: Vec<_> = doc.nodes().collect();
        let mut order = Vec::with_capacity(n);
        let mut stack: Vec<usize> = (0..n).rev().filter(|&i| parent_of[i].is_none()).collect();
        while let Some(i) = stack.pop() {
            order.push(i);
            let children: Vec<usize> = nodes[i].children().map(|c| c.index()).collect();
            stack.extend(children.into_iter().rev());
            if order.len() > n {
                break;
            }
        }
        if order.len() != n {
            return Err(AssetError::Hierarchy {
                file: self.file.clone(),
                detail: "the node graph has a cycle".into(),
            });
        }
        Ok((order, parent_of))
    }

    fn read_primitive(
        &mut self,
        prim: &gltf::Primitive<'_>,
        buffers: &[Vec<u8>],
        skin_joints: Option<usize>,
    ) -> Result<MeshPrimitive, AssetError> {
        use gltf::Semantic;
        let f32_only = [DataType::F32];
        for (sem, acc) in prim.attributes() {
            match sem {
                Semantic::Positions | Semantic::Normals => {
                    self.expect(&acc, &[Dimensions::Vec3], &f32_only, "POSITION/NORMAL")?
                }
                Semantic::Tangents => {
                    self.expect(&acc, &[Dimensions::Vec4], &f32_only, "TANGENT")?
                }
                Semantic::Joints(_) => self.expect(
                    &acc,
                    &[Dimensions::Vec4],
                    &[DataType::U8, DataType::U16],
                    "JOINTS_n",
                )?,
                Semantic::Weights(_) => self.expect(
                    &acc,
                    &[Dimensions::Vec4],
                    &[DataType::F32, DataType::U8, DataType::U16],
                    "WEIGHTS_n",
                )?,
                Semantic::TexCoords(_) => self.expect(
                    &acc,
                    &[Dimensions::Vec2],
                    &[DataType::F32, DataType::U8, DataType::U16],
                    "TEXCOORD_n",
                )?,
                _ => {}
            }
        }
        if let Some(acc) = prim.indices() {
            self.expect(
                &acc,
                &[Dimensions::Scalar],
                &[DataType::U8, DataType::U16, DataType::U32],
                "indices",
            )?;
        }
        for target in prim.morph_targets() {
            for acc in [target.positions(), target.normals(), target.tangents()]
                .into_iter()
                .flatten()
            {
                self.expect(&acc, &[Dimensions::Vec3], &f32_only, "morph target deltas")?;
            }
        }
        let reader = prim.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let positions: Vec<Vec3> = reader
            .read_positions()
            .ok_or_else(|| self.gltf_err(format!("primitive {} has no POSITION", prim.index())))?
            .map(Vec3::from)
            .collect();
        let n = positions.len() as u64;
        if n > self.limits.max_vertices {
            return Err(self.too_large("vertex count", self.limits.max_vertices, n));
        }
        let targets = prim.morph_targets().len() as u64;
        self.count_decoded(n * (48 + 40 * targets))?;
        let normals = reader.read_normals().map(|it| it.map(Vec3::from).collect());
        let tangents = reader
            .read_tangents()
            .map(|it| it.map(Vec4::from).collect());
        let uvs = reader
            .read_tex_coords(0)
            .map(|it| it.into_f32().map(Vec2::from).collect());
        let indices = reader.read_indices().map(|it| it.into_u32().collect());
        let morph_targets = reader
            .read_morph_targets()
            .map(|(p, nrm, t)| MorphTarget {
                name: None,
                positions: p.map(|it| it.map(Vec3::from).collect()),
                normals: nrm.map(|it| it.map(Vec3::from).collect()),
                tangents: t.map(|it| it.map(Vec3::from).collect()),
            })
            .collect();
        let influences = match skin_joints {
            Some(skin_joints) => {
                let mut sets = Vec::new();
                for set in 0..2 {
                    match (reader.read_joints(set), reader.read_weights(set)) {
                        (Some(j), Some(w)) => sets.push((
                            j.into_u16().collect::<Vec<_>>(),
                            w.into_f32().collect::<Vec<_>>(),
                        )),
                        _ => break,
                    }
                }
                if sets.is_empty() {
                    None
                } else {
                    let per_vertex = 4 * sets.len();
                    let mut joints = Vec::with_capacity(n as usize * per_vertex);
                    let mut weights = Vec::with_capacity(n as usize * per_vertex);
                    for v in 0..n as usize {
                        for (j, w) in &sets {
                            let (jv, wv) = (
                                j.get(v).copied().unwrap_or([0; 4]),
                                w.get(v).copied().unwrap_or([0.0; 4]),
                            );
                            joints.extend_from_slice(&jv);
                            weights.extend_from_slice(&wv);
                        }
                    }
                    Some(
                        Influences::new(per_vertex, joints, weights, n as usize, skin_joints)
                            .map_err(|e| self.anim(e))?,
                    )
                }
            }
            None => None,
        };
        let prim = MeshPrimitive {
            positions,
            normals,
            tangents,
            uvs,
            indices,
            influences,
            morph_targets,
        };
        if prim.positions.iter().any(|p| !p.is_finite()) {
            return Err(self.anim(rigstream_anim::AnimError::NonFinite {
                what: "vertex positions".into(),
            }));
        }
        prim.validate().map_err(|e| self.anim(e))?;
        Ok(prim)
    }

    fn read_clip(
        &mut self,
        anim: &gltf::Animation<'_>,
        buffers: &[Vec<u8>],
        joint_of_node: &[u16],
        slot_of_node: &[Option<usize>],
        skeleton: &Skeleton,
    ) -> Result<Clip, AssetError> {
        let name = anim
            .name()
            .map(str::to_string)
            .unwrap_or_else(|| format!("animation{}", anim.index()));
        let (mut ts, mut rs, mut ss, mut ws) = (vec![], vec![], vec![], vec![]);
        for channel in anim.channels() {
            let sampler = channel.sampler();
            let node = channel.target().node().index();
            let joint = joint_of_node[node];
            let interp = match sampler.interpolation() {
                GltfInterp::Step => Interpolation::Step,
                GltfInterp::Linear => Interpolation::Linear,
                GltfInterp::CubicSpline => Interpolation::CubicSpline,
            };
            let input = sampler.input();
            self.expect(
                &input,
                &[Dimensions::Scalar],
                &[DataType::F32],
                "animation input",
            )?;
            if input.count() as u64 > self.limits.max_keys {
                return Err(self.too_large(
                    "keys in one track",
                    self.limits.max_keys,
                    input.count() as u64,
                ));
            }
            let output = sampler.output();
            self.count_decoded(output.count() as u64 * 16 + input.count() as u64 * 4)?;
            let reader = channel.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
            let times: Vec<f32> = reader
                .read_inputs()
                .ok_or_else(|| self.gltf_err("animation sampler without input"))?
                .collect();
            let label = format!(
                "{} of node {node} in animation `{name}`",
                prop_name(channel.target().property())
            );
            // Check the output accessor's type before the gltf crate reads it (its readers
            // assert the element size: found by the import_gltf fuzzer).
            let ints = [
                DataType::F32,
                DataType::I8,
                DataType::U8,
                DataType::I16,
                DataType::U16,
            ];
            let (dims, types): (&[Dimensions], &[DataType]) = match channel.target().property() {
                Property::Translation | Property::Scale => (&[Dimensions::Vec3], &[DataType::F32]),
                Property::Rotation => (&[Dimensions::Vec4], &ints),
                Property::MorphTargetWeights => (&[Dimensions::Scalar], &ints),
            };
            self.expect(&output, dims, types, "animation output")?;
            let outputs = reader
                .read_outputs()
                .ok_or_else(|| self.gltf_err("animation sampler without output"))?;
            match (channel.target().property(), outputs) {
                (Property::Translation, ReadOutputs::Translations(it)) => {
                    self.expect(
                        &output,
                        &[Dimensions::Vec3],
                        &[DataType::F32],
                        "translation output",
                    )?;
                    let v = it.map(Vec3::from).collect();
                    ts.push(
                        Track::new(joint, interp, times, v, 1, &label).map_err(|e| self.anim(e))?,
                    );
                }
                (Property::Rotation, ReadOutputs::Rotations(it)) => {
                    self.expect(
                        &output,
                        &[Dimensions::Vec4],
                        &[
                            DataType::F32,
                            DataType::I8,
                            DataType::U8,
                            DataType::I16,
                            DataType::U16,
                        ],
                        "rotation output",
                    )?;
                    let v = it.into_f32().map(Quat::from_array).collect();
                    rs.push(
                        Track::new(joint, interp, times, v, 1, &label).map_err(|e| self.anim(e))?,
                    );
                }
                (Property::Scale, ReadOutputs::Scales(it)) => {
                    self.expect(
                        &output,
                        &[Dimensions::Vec3],
                        &[DataType::F32],
                        "scale output",
                    )?;
                    let v = it.map(Vec3::from).collect();
                    ss.push(
                        Track::new(joint, interp, times, v, 1, &label).map_err(|e| self.anim(e))?,
                    );
                }
                (Property::MorphTargetWeights, ReadOutputs::MorphTargetWeights(it)) => {
                    self.expect(
                        &output,
                        &[Dimensions::Scalar],
                        &[
                            DataType::F32,
                            DataType::I8,
                            DataType::U8,
                            DataType::I16,
                            DataType::U16,
                        ],
                        "weights output",
                    )?;
                    let Some(slot) = slot_of_node[node] else {
                        continue;
                    };
                    let values: Vec<f32> = it.into_f32().collect();
                    let per_key = if interp == Interpolation::CubicSpline {
                        3
                    } else {
                        1
                    };
                    let width = if times.is_empty() {
                        0
                    } else {
                        values.len() / (times.len() * per_key)
                    };
                    let expected = skeleton.morph_slots()[slot].defaults.len();
                    if width != expected {
                        return Err(self.gltf_err(format!(
                            "{label}: {} values for {} keys do not match the mesh's {expected} morph targets",
                            values.len(),
                            times.len()
                        )));
                    }
                    ws.push(
                        Track::new(slot as u16, interp, times, values, width, &label)
                            .map_err(|e| self.anim(e))?,
                    );
                }
                _ => {
                    return Err(
                        self.gltf_err(format!("{label}: output type does not match the path"))
                    );
                }
            }
        }
        let mut clip = Clip::new(
            name,
            ts,
            rs,
            ss,
            ws,
            skeleton.joint_count(),
            skeleton.morph_slots().len(),
        )
        .map_err(|e| self.anim(e))?;
        clip.markers = markers_from_extras(anim, clip.duration());
        Ok(clip)
    }
}

/// Markers from an animation's `extras`: `{"markers": [{"name": "left_foot", "time": 0.4}]}`
/// or `{"markers": {"left_foot": 0.4}}` (the convention rigstream reads; markers outside the
/// clip or with non-finite times are dropped, at most 256 are kept).
fn markers_from_extras(anim: &gltf::Animation<'_>, duration: f32) -> Vec<(String, f32)> {
    let Some(v) = anim
        .extras()
        .as_ref()
        .and_then(|raw| serde_json::from_str::<serde_json::Value>(raw.get()).ok())
    else {
        return Vec::new();
    };
    let mut out: Vec<(String, f32)> = match v.get("markers") {
        Some(serde_json::Value::Array(list)) => list
            .iter()
            .filter_map(|m| {
                Some((
                    m.get("name")?.as_str()?.to_owned(),
                    m.get("time")?.as_f64()? as f32,
                ))
            })
            .collect(),
        Some(serde_json::Value::Object(map)) => map
            .iter()
            .filter_map(|(k, t)| Some((k.clone(), t.as_f64()? as f32)))
            .collect(),
        _ => Vec::new(),
    };
    out.retain(|(n, t)| t.is_finite() && (0.0..=duration).contains(t) && n.len() <= 256);
    out.truncate(256);
    out
}

/// Every mesh attribute and morph target must name an existing accessor.
fn check_attribute_indices(root: &gltf::json::Root) -> Result<(), String> {
    let n = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let targets = prim.targets.iter().flatten();
            let target_indices =
                targets.flat_map(|t| [t.positions, t.normals, t.tangents].into_iter().flatten());
            let indices = prim
                .attributes
                .values()
                .copied()
                .chain(prim.indices)
                .chain(target_indices);
            for i in indices {
                if i.value() >= n {
                    return Err(format!(
                        "mesh {m} primitive {p} uses accessor {}, but the file has {n}",
                        i.value()
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Refuses enum fields the `gltf` crate left as `Invalid` (an unknown animation path,
/// interpolation, accessor type or primitive mode): its accessors `unwrap` them and would
/// panic (found by the `import_gltf` fuzzer).
fn check_enums(doc: &gltf::Document) -> Result<(), String> {
    use gltf::json::validation::Checked;
    let root = doc.as_json();
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            if matches!(ch.target.path, Checked::Invalid) {
                return Err(format!(
                    "animation {a} channel {c}: unknown target path; use translation, rotation, scale or weights"
                ));
            }
        }
        for (i, sm) in anim.samplers.iter().enumerate() {
            if matches!(sm.interpolation, Checked::Invalid) {
                return Err(format!(
                    "animation {a} sampler {i}: unknown interpolation; use STEP, LINEAR or CUBICSPLINE"
                ));
            }
        }
    }
    for (i, acc) in root.accessors.iter().enumerate() {
        if matches!(acc.component_type, Checked::Invalid) || matches!(acc.type_, Checked::Invalid) {
            return Err(format!(
                "accessor {i}: unknown component type or element type"
            ));
        }
        if let Some(sp) = &acc.sparse
            && matches!(sp.indices.component_type, Checked::Invalid)
        {
            return Err(format!("accessor {i}: unknown sparse index component type"));
        }
    }
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if matches!(prim.mode, Checked::Invalid) {
                return Err(format!("mesh {m} primitive {p}: unknown primitive mode"));
            }
        }
    }
    Ok(())
}

fn prop_name(p: Property) -> &'static str {
    match p {
        Property::Translation => "translation",
        Property::Rotation => "rotation",
        Property::Scale => "scale",
        Property::MorphTargetWeights => "weights",
    }
}

fn target_names(mesh: &gltf::Mesh<'_>, count: usize) -> Vec<String> {
    let from_extras = mesh
        .extras()
        .as_ref()
        .and_then(|raw| serde_json::from_str::<serde_json::Value>(raw.get()).ok())
        .and_then(|v| v.get("targetNames").cloned())
        .and_then(|v| serde_json::from_value::<Vec<String>>(v).ok());
    let mut names = from_extras.unwrap_or_default();
    names.truncate(count);
    while names.len() < count {
        names.push(format!("target{}", names.len()));
    }
    names
}

/// Checks a GLB header and chunk table before the `gltf` crate sees it (it overflows on a
/// declared length under 12).
fn check_glb_header(bytes: &[u8]) -> Result<(), String> {
    if !bytes.starts_with(b"glTF") {
        return Ok(());
    }
    if bytes.len() < 20 {
        return Err(format!(
            "GLB is {} bytes, shorter than its 12-byte header and first chunk header",
            bytes.len()
        ));
    }
    let word = |at: usize| {
        u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as u64
    };
    let version = word(4);
    if version != 2 {
        return Err(format!("GLB version {version}, only 2 is supported"));
    }
    let length = word(8);
    if length < 20 || length > bytes.len() as u64 {
        return Err(format!(
            "GLB header declares {length} bytes but the file has {}",
            bytes.len()
        ));
    }
    let mut at = 12u64;
    while at < length {
        if at + 8 > length {
            return Err("GLB chunk header is truncated".into());
        }
        let chunk_len = word(at as usize);
        if at + 8 + chunk_len > length {
            return Err(format!(
                "GLB chunk at byte {at} declares {chunk_len} bytes, past the end of the file"
            ));
        }
        at += 8 + chunk_len;
    }
    Ok(())
}
