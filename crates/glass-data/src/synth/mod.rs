//! Synthetic RGB-D scenes in the 7-Scenes raw layout, for checking a training setup in
//! minutes without a real dataset.
//!
//! The pipeline, in the order the data travel:
//! - [`layout`]: a random room (floor, walls, ceiling) with furniture-like solids, posters and
//!   lamps ([`scene`] holds the types and the analytic ray intersections, [`bvh`] the
//!   acceleration tree, [`texture`] the procedural, partly repetitive textures);
//! - [`trajectory`]: a smooth hand-held camera path looking at content;
//! - [`render`]: the multi-threaded ray caster (radiance with Lambertian shading, depth along
//!   the optical axis);
//! - [`noise`]: the RGB-D sensor (exposure, blur, noise; Kinect-like depth noise and holes);
//! - [`variety`]: how much rooms, cameras and sensors vary: [`Variety::Narrow`] (the default,
//!   the renderer the bundled models were trained on, byte for byte) or [`Variety::Wide`]
//!   (domain randomisation: room size and shape, furniture, 16 texture families, lights,
//!   intrinsics, exposure, white balance, blur, noise, depth noise and holes);
//! - [`writer`]: 7-Scenes files (`frame-XXXXXX.{color.png,depth.png,pose.txt}`, intrinsics,
//!   splits) and [`contact_sheet`], a picture for a person.
//!
//! Determinism: every random choice comes from a ChaCha stream keyed by the seed and by what
//! it is for (scene index, sequence, frame, image row), never from a shared generator, so
//! scene s of seed S is the same bytes whatever else is rendered and however threads run.

pub mod bvh;
pub mod contact_sheet;
pub mod layout;
pub mod math;
pub mod noise;
pub mod render;
pub mod scene;
pub mod shadow;
pub mod texture;
pub mod trajectory;
pub mod variety;
pub mod writer;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use layout::{
    random_room, random_scene, random_scene_wide, random_scene_with_detail, SceneDetail,
};
pub use noise::{SensorModel, SensorOptions};
pub use render::{render, RenderCamera, RenderedFrame};
pub use scene::Scene;
pub use trajectory::{hand_held, hand_held_with, CameraModel, Trajectory, WalkPlan};
pub use variety::{room_intrinsics, scale_intrinsics, SensorVariety, Variety};
pub use writer::{write_dataset, SynthConfig, SynthSummary};

/// Stream ids: what a random stream is for (the first key after the seed).
pub(crate) const STREAM_SCENE: u64 = 1;
pub(crate) const STREAM_TRAJECTORY: u64 = 2;
pub(crate) const STREAM_SENSOR: u64 = 3;
pub(crate) const STREAM_TOUR: u64 = 4;

/// SplitMix64: a bijective 64-bit mixer (decorrelates nearby keys).
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The random stream for `keys` under `seed`: the same keys always give the same stream, and
/// different keys give independent-looking ones.
pub fn stream_rng(seed: u64, keys: &[u64]) -> ChaCha8Rng {
    let mut state = splitmix64(seed);
    for &key in keys {
        state = splitmix64(state ^ splitmix64(key));
    }
    let mut bytes = [0u8; 32];
    for chunk in bytes.chunks_mut(8) {
        state = splitmix64(state);
        chunk.copy_from_slice(&state.to_le_bytes());
    }
    ChaCha8Rng::from_seed(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_depend_on_every_key() {
        let draw = |keys: &[u64]| stream_rng(7, keys).random::<u64>();
        assert_eq!(draw(&[1, 2]), draw(&[1, 2]));
        assert_ne!(draw(&[1, 2]), draw(&[2, 1]));
        assert_ne!(draw(&[1, 2]), draw(&[1, 2, 0]));
        assert_ne!(
            stream_rng(7, &[1]).random::<u64>(),
            stream_rng(8, &[1]).random::<u64>()
        );
    }
}
