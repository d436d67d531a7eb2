//! The shared test vectors and the malformed-stream corpus in `tests/vectors/`, which the
//! Python and TypeScript decoders check too.
//!
//! `RIGSTREAM_BLESS=1 cargo test -p rigstream-codec --test vectors` rewrites them after a
//! deliberate format change (bump the version byte: committed streams must keep decoding).

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::path::PathBuf;

use rigstream_codec::StreamFile;
use serde_json::{Value, json};

fn dir() -> PathBuf {
    common::root().join("tests/vectors")
}

fn read_json(path: &std::path::Path) -> Value {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn bless() -> bool {
    std::env::var_os("RIGSTREAM_BLESS").is_some()
}

#[test]
fn committed_vectors_decode_to_their_expected_values_and_encoding_is_stable() {
    let mut manifest = Vec::new();
    for (name, stream) in common::vectors() {
        let bytes = stream.write();
        let expected = common::expected_bytes(&stream);
        let (sp, ep) = (
            dir().join(format!("{name}.rgst")),
            dir().join(format!("{name}.expected.bin")),
        );
        if bless() {
            std::fs::write(&sp, &bytes).unwrap();
            std::fs::write(&ep, &expected).unwrap();
        }
        let committed = std::fs::read(&sp).unwrap_or_else(|e| panic!("{}: {e}", sp.display()));
        // Old streams must keep decoding to the same values…
        let parsed = StreamFile::read(&committed).unwrap();
        assert_eq!(
            common::expected_bytes(&parsed),
            std::fs::read(&ep).unwrap(),
            "{name}: decoded values changed"
        );
        // …and the encoder must keep writing the same bytes (else bump the version and bless).
        assert!(committed == bytes, "{name}: the encoder's output changed");
        manifest.push(json!({
            "name": name,
            "stream": format!("{name}.rgst"),
            "expected": format!("{name}.expected.bin"),
            "profile": stream.layout.profile.name(),
            "hz": stream.hz,
            "joints": stream.layout.joint_count(),
            "morph_weights": stream.layout.morph_defaults.len(),
            "frames": stream.frames.len(),
        }));
    }
    let manifest = json!({"format": "rigstream.vectors/1", "vectors": manifest});
    let mp = dir().join("vectors.json");
    if bless() {
        std::fs::write(&mp, serde_json::to_string_pretty(&manifest).unwrap() + "\n").unwrap();
    }
    let committed: Value = serde_json::from_slice(&std::fs::read(&mp).unwrap()).unwrap();
    assert_eq!(committed, manifest, "vectors.json is stale");
}

/// Streams of earlier format versions (`tests/vectors/v1/`: layout 1, frames 1 with
/// Rice-coded deltas; `tests/vectors/v2/`: layout 2, frames 2 with range-coded deltas and an
/// undamped prediction), kept as the encoder wrote them: every decoder must go on decoding
/// them to the same values.
#[test]
fn earlier_versions_streams_still_decode_to_their_expected_values() {
    for version in [1u8, 2] {
        let d = dir().join(format!("v{version}"));
        let manifest = read_json(&d.join("vectors.json"));
        let entries = manifest["vectors"].as_array().unwrap();
        assert!(entries.len() >= 8);
        for e in entries {
            let name = e["name"].as_str().unwrap();
            let bytes = std::fs::read(d.join(e["stream"].as_str().unwrap())).unwrap();
            let parsed = StreamFile::read(&bytes).unwrap_or_else(|err| panic!("{name}: {err}"));
            assert!(
                parsed.frames.iter().all(|(_, f)| f[0] >> 4 == version),
                "v{version}/{name}: every frame of version {version}"
            );
            assert_eq!(
                common::expected_bytes(&parsed),
                std::fs::read(d.join(e["expected"].as_str().unwrap())).unwrap(),
                "v{version}/{name}: decoded values changed"
            );
        }
    }
}

/// The malformed corpora of earlier versions (`tests/vectors/v1/malformed/`,
/// `tests/vectors/v2/malformed/`), kept as they were: the old paths must go on refusing
/// them with the same codes.
#[test]
fn earlier_versions_malformed_corpora_give_the_listed_error() {
    for version in [1, 2] {
        let d = dir().join(format!("v{version}/malformed"));
        let list = read_json(&d.join("malformed.json"));
        let cases = list["cases"].as_array().unwrap();
        assert!(cases.len() >= 20);
        for c in cases {
            let file = c["file"].as_str().unwrap();
            let bytes = std::fs::read(d.join(file)).unwrap();
            let got = StreamFile::read(&bytes).and_then(|s| s.decode_all().map(|_| ()));
            let err = got.expect_err(file);
            assert_eq!(
                err.code(),
                c["error"].as_str().unwrap(),
                "v{version}/{file}: {err}"
            );
        }
    }
}

/// Byte offset of the layout and of each frame record in a stream file.
struct Offsets {
    layout: usize,
    frame_count: usize,
    /// (record start, payload start, payload length)
    frames: Vec<(usize, usize, usize)>,
}

fn offsets(b: &[u8]) -> Offsets {
    let mut p = 9;
    for _ in 0..2 {
        let n = u16::from_le_bytes([b[p], b[p + 1]]) as usize;
        p += 2;
        for _ in 0..n {
            let l = u16::from_le_bytes([b[p], b[p + 1]]) as usize;
            p += 2 + l;
        }
    }
    let ll = u32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize;
    let layout = p + 4;
    p = layout + ll;
    let frame_count = p;
    let n = u32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize;
    p += 4;
    let mut frames = Vec::new();
    for _ in 0..n {
        let start = p;
        while b[p] & 0x80 != 0 {
            p += 1;
        }
        p += 1;
        let len = u32::from_le_bytes(b[p..p + 4].try_into().unwrap()) as usize;
        frames.push((start, p + 4, len));
        p += 4 + len;
    }
    Offsets {
        layout,
        frame_count,
        frames,
    }
}

/// Removes frame record `i`, fixing the frame count.
fn drop_frame(b: &[u8], i: usize) -> Vec<u8> {
    let o = offsets(b);
    let (start, payload, len) = o.frames[i];
    let mut out = [&b[..start], &b[payload + len..]].concat();
    let n = o.frames.len() as u32 - 1;
    out[o.frame_count..o.frame_count + 4].copy_from_slice(&n.to_le_bytes());
    out
}

/// Replaces the payload of frame `i`.
fn replace_payload(b: &[u8], i: usize, payload: &[u8]) -> Vec<u8> {
    let (_, start, len) = offsets(b).frames[i];
    let mut out = b[..start - 4].to_vec();
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&b[start + len..]);
    out
}

/// The malformed corpus: (file name, bytes, expected error code).
fn malformed() -> Vec<(&'static str, Vec<u8>, &'static str)> {
    let vectors = common::vectors();
    let get = |n: &str| {
        vectors
            .iter()
            .find(|(name, _)| name == n)
            .unwrap()
            .1
            .write()
    };
    let good = get("cmu_02_01_walk_exact_60");
    let raw = get("synthetic_raw_30");
    let o = offsets(&good);
    let set = |b: &[u8], at: usize, v: &[u8]| {
        let mut b = b.to_vec();
        b[at..at + v.len()].copy_from_slice(v);
        b
    };
    let (_, f0, f0len) = o.frames[0];
    let (_, f3, f3len) = o.frames[3];
    let mut extra = good[f3..f3 + f3len].to_vec();
    extra.push(0);
    let cut = good[f3..f3 + f3len - 1].to_vec();
    let (_, r0, _) = offsets(&raw).frames[0];
    let crowd = get("cmu_02_01_walk_crowd_60");
    let oc = offsets(&crowd);
    let (_, c3, c3len) = oc.frames[3];
    let crowd_cut = crowd[c3..c3 + c3len - 1].to_vec();
    let mut crowd_extra = crowd[c3..c3 + c3len].to_vec();
    crowd_extra.push(0);
    vec![
        ("empty.rgst", vec![], "bad_magic"),
        ("bad_magic.rgst", set(&good, 0, b"RGSX"), "bad_magic"),
        (
            "future_file_version.rgst",
            set(&good, 4, &[9]),
            "unsupported_version",
        ),
        ("truncated_header.rgst", good[..9].to_vec(), "truncated"),
        (
            "huge_name.rgst",
            set(&good, 11, &60000u16.to_le_bytes()),
            "limit_exceeded",
        ),
        (
            "truncated_layout.rgst",
            good[..o.layout + 40].to_vec(),
            "truncated",
        ),
        (
            "layout_future_version.rgst",
            set(&good, o.layout, &[9]),
            "unsupported_version",
        ),
        (
            "layout_bad_profile.rgst",
            set(&good, o.layout + 1, &[7]),
            "malformed",
        ),
        (
            "layout_bad_parent.rgst",
            set(&good, o.layout + 8 + 52, &0x7777u16.to_le_bytes()),
            "malformed",
        ),
        (
            "huge_frame_count.rgst",
            set(&good, o.frame_count, &u32::MAX.to_le_bytes()),
            "limit_exceeded",
        ),
        (
            "truncated_frame.rgst",
            good[..good.len() - 3].to_vec(),
            "truncated",
        ),
        (
            "trailing_bytes.rgst",
            [good.clone(), vec![0, 0]].concat(),
            "malformed",
        ),
        (
            "decreasing_ticks.rgst",
            set(&good, o.frames[2].0, &[0]),
            "malformed",
        ),
        (
            "missing_keyframe.rgst",
            drop_frame(&good, 0),
            "out_of_sequence",
        ),
        (
            "missing_delta.rgst",
            drop_frame(&good, 5),
            "out_of_sequence",
        ),
        (
            "frame_future_version.rgst",
            set(&good, f0, &[0xf0]),
            "unsupported_version",
        ),
        (
            "unknown_frame_kind.rgst",
            set(&good, f0, &[0x13]),
            "malformed",
        ),
        (
            "unknown_frame_kind_v2.rgst",
            set(&good, f0, &[0x25]),
            "malformed",
        ),
        (
            "unknown_frame_kind_v3.rgst",
            set(&good, f0, &[0x35]),
            "malformed",
        ),
        (
            "fresh_keyframe_in_version_1.rgst",
            set(&good, f0, &[0x14]),
            "malformed",
        ),
        (
            "delta_cut_short.rgst",
            replace_payload(&good, 3, &cut),
            "truncated",
        ),
        (
            "raw_frame_in_exact_stream.rgst",
            set(&good, f0, &[0x12]),
            "malformed",
        ),
        (
            "frame_trailing_byte.rgst",
            replace_payload(&good, 3, &extra),
            "malformed",
        ),
        (
            "truncated_keyframe_bits.rgst",
            replace_payload(&good, 0, &good[f0..f0 + f0len / 2]),
            "truncated",
        ),
        (
            "raw_nan.rgst",
            set(&raw, r0 + 1, &f32::NAN.to_le_bytes()),
            "malformed",
        ),
        (
            "crowd_delta_cut_short.rgst",
            replace_payload(&crowd, 3, &crowd_cut),
            "truncated",
        ),
        (
            "crowd_delta_trailing_byte.rgst",
            replace_payload(&crowd, 3, &crowd_extra),
            "malformed",
        ),
        (
            "crowd_missing_delta.rgst",
            drop_frame(&crowd, 5),
            "out_of_sequence",
        ),
        (
            "range_delta_in_crowd_stream.rgst",
            set(&crowd, c3, &[0x33]),
            "malformed",
        ),
        (
            "rice_delta_in_exact_stream.rgst",
            set(&good, f3, &[0x36]),
            "malformed",
        ),
        (
            "rice_delta_in_version_2.rgst",
            set(&crowd, c3, &[0x26]),
            "malformed",
        ),
        (
            "unknown_frame_kind_crowd.rgst",
            set(&crowd, c3, &[0x37]),
            "malformed",
        ),
    ]
}

#[test]
fn malformed_corpus_gives_the_listed_error_and_never_panics() {
    let mdir = dir().join("malformed");
    let cases = malformed();
    if bless() {
        for (name, bytes, _) in &cases {
            std::fs::write(mdir.join(name), bytes).unwrap();
        }
        let list: Vec<Value> = cases
            .iter()
            .map(|(n, _, c)| json!({"file": n, "error": c}))
            .collect();
        let m = json!({"format": "rigstream.malformed/1", "cases": list});
        std::fs::write(
            mdir.join("malformed.json"),
            serde_json::to_string_pretty(&m).unwrap() + "\n",
        )
        .unwrap();
    }
    let m: Value =
        serde_json::from_slice(&std::fs::read(mdir.join("malformed.json")).unwrap()).unwrap();
    let listed = m["cases"].as_array().unwrap();
    assert_eq!(listed.len(), cases.len());
    for case in listed {
        let file = case["file"].as_str().unwrap();
        let bytes = std::fs::read(mdir.join(file)).unwrap();
        let got = StreamFile::read(&bytes).and_then(|s| s.decode_all().map(|_| ()));
        let err = got.expect_err(file);
        assert_eq!(err.code(), case["error"].as_str().unwrap(), "{file}: {err}");
        assert!(!err.to_string().is_empty());
    }
}

#[test]
fn every_truncation_and_byte_flip_is_an_error_or_a_decode_never_a_panic() {
    let vectors = common::vectors();
    for (name, stream) in vectors.iter().filter(|(n, _)| n.starts_with("synthetic")) {
        let bytes = stream.write();
        for cut in 0..bytes.len() {
            let r = StreamFile::read(&bytes[..cut]).and_then(|s| s.decode_all().map(|_| ()));
            assert!(r.is_err(), "{name}: truncation at {cut} accepted");
        }
        for i in 0..bytes.len() {
            for bit in [0x01u8, 0x10, 0x80] {
                let mut b = bytes.clone();
                b[i] ^= bit;
                let _ = StreamFile::read(&b).and_then(|s| s.decode_all().map(|_| ()));
            }
        }
    }
}
