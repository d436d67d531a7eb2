//! Stage 8: every material's base colour, and the images its base-colour texture samples
//! (each read once, sniffed as PNG or JPEG, counted against the decoded bytes; other images
//! are not read).

use crate::AssetError;
use crate::asset::{ImageData, Material};

use super::{BufferSource, Importer};

impl Importer<'_> {
    /// Base colour of every material, with the images that base-colour textures use (other
    /// images are not read).
    pub(super) fn read_materials(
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

    /// One image's bytes (from a buffer view or a URI), refused unless PNG or JPEG.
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
}
