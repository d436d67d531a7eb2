//! Shared helpers of the render tests: the GPU (which must exist: CI has lavapipe), the test
//! assets, and golden images.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use rigstream_assets::{Asset, Limits, import_file};
use rigstream_render::{Backend, Gpu, Image, diff};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Imports `tests/assets/<rel>`.
pub fn asset(rel: &str) -> Asset {
    import_file(
        &root().join("tests/assets").join(rel),
        1.0,
        &Limits::default(),
    )
    .unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The one GPU of the test process. No adapter fails the test: CI installs lavapipe, so a
/// missing GPU is a broken environment, not a reason to skip.
pub fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| {
        let backend = Backend::from_env().expect("RIGSTREAM_GPU_BACKEND");
        let gpu = Gpu::new(backend).unwrap_or_else(|e| {
            panic!(
                "{e} — the render tests need a GPU; install mesa-vulkan-drivers (./test.sh does)"
            )
        });
        eprintln!("render tests on {}", gpu.describe());
        Arc::new(gpu)
    })
    .clone()
}

/// Where test renders are written for a person to look at (`target/render-artifacts`).
pub fn artifacts() -> PathBuf {
    let dir = root().join("target/render-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Mean and 99th-percentile tolerances of golden comparisons (0..255 per channel, averaged
/// over RGB). Set on lavapipe (llvmpipe, Mesa 22.3.6); another rasteriser's edges differ.
pub const GOLDEN_MEAN: f32 = 1.5;
/// See [`GOLDEN_MEAN`].
pub const GOLDEN_P99: f32 = 40.0;

/// Compares `img` with `tests/goldens/<name>.png` (writes it when `RIGSTREAM_BLESS=1`), and
/// saves the render under [`artifacts`].
pub fn check_golden(name: &str, img: &Image) {
    let png = img.encode(rigstream_render::Encoding::Png).unwrap();
    std::fs::write(artifacts().join(format!("{name}.png")), &png).unwrap();
    let path = root().join("tests/goldens").join(format!("{name}.png"));
    if std::env::var("RIGSTREAM_BLESS").as_deref() == Ok("1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &png).unwrap();
        return;
    }
    let golden = Image::from_png(
        &std::fs::read(&path)
            .unwrap_or_else(|e| panic!("{}: {e}; RIGSTREAM_BLESS=1 writes it", path.display())),
    )
    .unwrap();
    let d = diff(img, &golden).unwrap();
    eprintln!("{name}: mean {:.3} p99 {:.1}", d.mean, d.p99);
    assert!(
        d.mean <= GOLDEN_MEAN && d.p99 <= GOLDEN_P99,
        "{name} differs from its golden: mean {:.3} (≤ {GOLDEN_MEAN}), p99 {:.1} (≤ {GOLDEN_P99}); \
         see target/render-artifacts/{name}.png",
        d.mean,
        d.p99
    );
}

/// Pixels that are not the background colour.
pub fn covered(img: &Image, background: [u8; 3]) -> usize {
    img.rgba
        .chunks_exact(4)
        .filter(|p| (0..3).any(|i| (p[i] as i32 - background[i] as i32).abs() > 8))
        .count()
}
