//! Stage 3's accessor checks: every accessor's element count, byte range (its buffer view,
//! and a sparse accessor's index and value views and index values) before anything reads
//! it, and each reader's expected element type.

use gltf::accessor::{DataType, Dimensions};

use crate::AssetError;

use super::Importer;

impl Importer<'_> {
    /// Checks that `acc` stays under the element cap and reads only bytes its buffers hold.
    pub(super) fn check_accessor(
        &self,
        acc: &gltf::Accessor<'_>,
        buffers: &[Vec<u8>],
    ) -> Result<(), AssetError> {
        let count = acc.count() as u64;
        if count > self.limits.max_accessor_elements {
            return Err(self.too_large(
                "accessor element count",
                self.limits.max_accessor_elements,
                count,
            ));
        }
        let elem = acc.size() as u64;
        if let Some(view) = acc.view() {
            self.check_range(acc, buffers, &view, acc.offset() as u64, count, elem)?;
        }
        if let Some(sparse) = acc.sparse() {
            self.check_sparse(acc, buffers, &sparse, count, elem)?;
        }
        Ok(())
    }

    fn bad_accessor(&self, acc: &gltf::Accessor<'_>, detail: String) -> AssetError {
        AssetError::BadAccessor {
            file: self.file.clone(),
            accessor: acc.index(),
            detail,
        }
    }

    /// `count` elements of `elem` bytes from `offset` in `view` (at its stride) lie inside the
    /// view, and the view inside its buffer.
    fn check_range(
        &self,
        acc: &gltf::Accessor<'_>,
        buffers: &[Vec<u8>],
        view: &gltf::buffer::View<'_>,
        offset: u64,
        count: u64,
        elem: u64,
    ) -> Result<(), AssetError> {
        let data = &buffers[view.buffer().index()];
        let view_end = view.offset() as u64 + view.length() as u64;
        if view_end > data.len() as u64 {
            return Err(self.bad_accessor(
                acc,
                format!(
                    "buffer view {} ends at byte {view_end}, past its buffer of {} bytes",
                    view.index(),
                    data.len()
                ),
            ));
        }
        if count == 0 {
            return Ok(());
        }
        let stride = view.stride().map(|s| s as u64).unwrap_or(elem);
        if stride < elem {
            // The spec requires byteStride ≥ the element size; the gltf crate asserts it
            // (found by the import_gltf fuzzer).
            return Err(self.bad_accessor(
                acc,
                format!(
                    "buffer view {} has byteStride {stride}, smaller than its {elem}-byte elements",
                    view.index()
                ),
            ));
        }
        let end = offset + stride * (count - 1) + elem;
        if end > view.length() as u64 {
            return Err(self.bad_accessor(
                acc,
                format!(
                    "reads {count} elements up to byte {end}, past the end of buffer view {} ({} bytes)",
                    view.index(),
                    view.length()
                ),
            ));
        }
        Ok(())
    }

    /// A sparse accessor's index and value views are in range, and so is every index (or the
    /// reader would write out of bounds).
    fn check_sparse(
        &self,
        acc: &gltf::Accessor<'_>,
        buffers: &[Vec<u8>],
        sparse: &gltf::accessor::sparse::Sparse<'_>,
        count: u64,
        elem: u64,
    ) -> Result<(), AssetError> {
        let n = sparse.count() as u64;
        if n > count {
            return Err(self.bad_accessor(
                acc,
                format!("sparse count {n} exceeds the accessor count {count}"),
            ));
        }
        let idx = sparse.indices();
        let isize = match idx.index_type() {
            gltf::accessor::sparse::IndexType::U8 => 1,
            gltf::accessor::sparse::IndexType::U16 => 2,
            gltf::accessor::sparse::IndexType::U32 => 4,
        };
        self.check_range(acc, buffers, &idx.view(), idx.offset() as u64, n, isize)?;
        let vals = sparse.values();
        self.check_range(acc, buffers, &vals.view(), vals.offset() as u64, n, elem)?;
        let data = &buffers[idx.view().buffer().index()];
        let base = idx.view().offset() + idx.offset();
        for i in 0..n as usize {
            let at = base + i * isize as usize;
            let v = match isize {
                1 => data[at] as u64,
                2 => u16::from_le_bytes([data[at], data[at + 1]]) as u64,
                _ => {
                    u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]) as u64
                }
            };
            if v >= count {
                return Err(self.bad_accessor(
                    acc,
                    format!("sparse index {v} is past the accessor count {count}"),
                ));
            }
        }
        Ok(())
    }

    /// Refuses `acc` unless its element shape is one of `dims` and its component type one of
    /// `types` (checked before a `gltf` reader, which asserts them, sees it).
    pub(super) fn expect(
        &self,
        acc: &gltf::Accessor<'_>,
        dims: &[Dimensions],
        types: &[DataType],
        what: &str,
    ) -> Result<(), AssetError> {
        if !dims.contains(&acc.dimensions()) || !types.contains(&acc.data_type()) {
            return Err(self.bad_accessor(
                acc,
                format!(
                    "{what} must be {dims:?} of {types:?}, found {:?} of {:?}",
                    acc.dimensions(),
                    acc.data_type()
                ),
            ));
        }
        Ok(())
    }
}
