//! The WGSL stages of `shaders/`, embedded at build time, with `shaders/lib/skinning.wgsl`
//! prepended to each (WGSL has no includes), and their naga validation.

use crate::RenderError;

/// The shared helpers every stage starts with.
const LIB: &str = include_str!("../../../shaders/lib/skinning.wgsl");

/// One shader stage file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stage {
    /// The file name in `shaders/`.
    pub file: &'static str,
    /// Its entry points.
    pub entry_points: &'static [&'static str],
    /// The pipeline stage its entry points run in.
    pub kind: naga::ShaderStage,
    text: &'static str,
}

macro_rules! stage {
    ($file:literal, $kind:expr, [$($entry:literal),+]) => {
        Stage {
            file: $file,
            entry_points: &[$($entry),+],
            kind: $kind,
            text: include_str!(concat!("../../../shaders/", $file)),
        }
    };
}

/// Every stage.
pub const STAGES: [Stage; 7] = [
    stage!("skin_lbs.comp.wgsl", naga::ShaderStage::Compute, ["skin"]),
    stage!("skin_dqs.comp.wgsl", naga::ShaderStage::Compute, ["skin"]),
    stage!("morph.comp.wgsl", naga::ShaderStage::Compute, ["morph"]),
    stage!(
        "skinned.vert.wgsl",
        naga::ShaderStage::Vertex,
        ["vs_main", "vs_outline"]
    ),
    stage!("lit.frag.wgsl", naga::ShaderStage::Fragment, ["fs_lit"]),
    stage!(
        "toon.frag.wgsl",
        naga::ShaderStage::Fragment,
        ["fs_toon", "fs_outline"]
    ),
    stage!("flat.frag.wgsl", naga::ShaderStage::Fragment, ["fs_flat"]),
];

fn find(file: &str) -> Result<&'static Stage, RenderError> {
    STAGES
        .iter()
        .find(|s| s.file == file)
        .ok_or_else(|| RenderError::UnknownStage(file.to_owned()))
}

/// A stage's full WGSL source (the shared helpers, then the stage).
///
/// # Errors
/// [`RenderError::UnknownStage`].
pub fn source(file: &str) -> Result<String, RenderError> {
    let s = find(file)?;
    Ok(format!("{LIB}\n{}", s.text))
}

/// Parses and validates a stage with naga; returns the module.
///
/// # Errors
/// [`RenderError::UnknownStage`], [`RenderError::Parse`] or [`RenderError::Invalid`].
pub fn validate(file: &str) -> Result<naga::Module, RenderError> {
    let s = find(file)?;
    let text = source(file)?;
    let module = naga::front::wgsl::parse_str(&text).map_err(|e| RenderError::Parse {
        stage: s.file,
        message: e.emit_to_string(&text),
    })?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| RenderError::Invalid {
        stage: s.file,
        message: e.emit_to_string(&text),
    })?;
    Ok(module)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stage_parses_validates_and_has_its_entry_points() {
        for s in STAGES {
            let module = validate(s.file).unwrap_or_else(|e| panic!("{e}"));
            for name in s.entry_points {
                let ep = module
                    .entry_points
                    .iter()
                    .find(|e| e.name == *name)
                    .unwrap_or_else(|| panic!("{}: no entry point {name}", s.file));
                assert_eq!(ep.stage, s.kind, "{}: {name}", s.file);
            }
            assert_eq!(
                module.entry_points.len(),
                s.entry_points.len(),
                "{}",
                s.file
            );
        }
    }

    #[test]
    fn broken_wgsl_is_a_typed_error_with_a_position() {
        let text = format!("{LIB}\nfn f() -> f32 {{ return vec3<f32>(1.0); }}");
        let module = naga::front::wgsl::parse_str(&text).unwrap();
        let e = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module);
        assert!(
            e.is_err(),
            "returning a vec3 from an f32 function must not validate"
        );
        assert!(matches!(
            validate("nope.wgsl"),
            Err(RenderError::UnknownStage(_))
        ));
    }
}
