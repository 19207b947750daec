//! The default renderer (the narrow variety) writes the same bytes as the renderer of commit
//! d9d5fb6, before the wide variety existed: the bundled models were trained on its output and
//! other tests pin its figures. The expected hashes were computed by this file at d9d5fb6.
//! Two small renders (160x120, preview detail: roaming walks, shared tours) and one frame at
//! the full size and detail `glass synth` uses.

use std::collections::BTreeMap;
use std::path::Path;

use glass_data::synth::render::RenderCamera;
use glass_data::synth::{write_dataset, SceneDetail, SynthConfig, WalkPlan};
use glass_geometry::{Intrinsics, Se3};

/// Every file under `dir` by relative path, `synth.txt` left out (its first line names the
/// crate version, which moves on without the renderer changing).
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path
                    .strip_prefix(dir)
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                if rel != "synth.txt" {
                    files.insert(rel, std::fs::read(&path).unwrap());
                }
            }
        }
    }
    files
}

/// FNV-1a (64 bit) over every path and its bytes, in path order: a stable digest with no
/// dependency.
fn digest(files: &BTreeMap<String, Vec<u8>>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for (path, bytes) in files {
        eat(path.as_bytes());
        eat(&(bytes.len() as u64).to_le_bytes());
        eat(bytes);
    }
    format!("{h:016x} ({} files)", files.len())
}

fn render_digest(config: &SynthConfig) -> String {
    let out = tempfile::tempdir().unwrap();
    write_dataset(out.path(), config, false, &|| {}).unwrap();
    digest(&tree(out.path()))
}

fn small(seed: u64, scenes: u32, walks: WalkPlan) -> SynthConfig {
    let intrinsics = RenderCamera {
        intrinsics: Intrinsics::KINECT_V1,
        width: 640,
        height: 480,
        camera_to_world: Se3::identity(),
    }
    .downscaled(4)
    .intrinsics;
    SynthConfig {
        scenes,
        frames_per_scene: 6,
        sequences: 2,
        seed,
        width: 160,
        height: 120,
        intrinsics,
        detail: SceneDetail::PREVIEW,
        walks,
        ..SynthConfig::default()
    }
}

#[test]
fn small_default_renders_are_the_bytes_of_d9d5fb6() {
    assert_eq!(
        render_digest(&small(1000, 2, WalkPlan::Roaming)),
        "3afc371fcf0a8108 (47 files)"
    );
    assert_eq!(
        render_digest(&small(5000, 1, WalkPlan::SharedTour)),
        "e176ac058e1d11fa (24 files)"
    );
}

#[test]
fn a_full_size_default_frame_is_the_bytes_of_d9d5fb6() {
    let config = SynthConfig {
        scenes: 1,
        frames_per_scene: 2,
        sequences: 1,
        seed: 1000,
        ..SynthConfig::default()
    };
    assert_eq!(render_digest(&config), "d3c39b49dcd15446 (11 files)");
}
