//! How much rooms, cameras and sensors vary from one room or walk to the next.
//!
//! [`Variety::Narrow`] is the renderer the bundled models were trained on, byte for byte: rooms
//! of 3.8-6.5 x 3.8-6.5 x 2.5-3.0 m, one or two warm-white ceiling lamps, Kinect v1
//! intrinsics (585, 585, 320, 240) for every room, the same sensor for every walk (exposure
//! drift +-0.3 EV, blur 0.6-0.8 px, fixed noise and holes).
//!
//! [`Variety::Wide`] randomises the domain so that what stays constant across rooms is the
//! relation between image and geometry. Every draw comes from its own stream (keyed by the
//! seed, [`STREAM_WIDE_SCENE`] / [`STREAM_WIDE_CAMERA`] / [`STREAM_WIDE_SENSOR`] and the room
//! and walk), so no narrow stream moves. Per room (see [`layout::random_scene_wide`] for the
//! layout):
//! - size [`WIDE_ROOM_SIDE_M`] x [`WIDE_ROOM_SIDE_M`] x [`WIDE_ROOM_HEIGHT_M`]: from a small
//!   bedroom or office to a living room or open-plan office (narrow: 3.8-6.5 m);
//! - shape: a box, an L (a floor-to-ceiling block cut out of one corner), a chimney breast (a
//!   block protruding from a wall) or both;
//! - 2-11 pieces of furniture along the walls with per-room weights over the kinds (a room of
//!   bookshelves, one of crates), 0-2 items in the middle (0-4 above 30 m^2), 0-3 wall
//!   shelves, 0-7 posters and pictures;
//! - floor, walls, ceiling and furniture from 16 procedural texture families (plaster, plain
//!   paint, wood planks, chevron parquet, tiles, hexagonal tiles, terrazzo, concrete, carpet,
//!   woven fabric, plaid, stripes, bricks, motif wallpaper, posters, pictures), colours drawn
//!   over the whole hue circle;
//! - 1-4 lights (ceiling lamps, some wall lamps) of colour temperature
//!   [`WIDE_LIGHT_KELVIN`], total power [`WIDE_LIGHT_POWER`] scaled with the floor area,
//!   ambient [`WIDE_AMBIENT`] (a dim room lit by lamps to a bright diffuse one);
//! - the camera: fx = fy in [`WIDE_FOCAL_PX`] at 640x480 (horizontal field of view 53-67
//!   degrees: phones, Kinects and RealSense cameras sit in it; Kinect v1 is 585), principal
//!   point within [`WIDE_PRINCIPAL_JITTER_PX`] of the image centre (calibrations of such
//!   cameras put it a few pixels off). Per room, not per walk: `glass prepare 7scenes` keeps
//!   one `camera-intrinsics.txt` per scene (2D3D-MATR's layout), so the walks of a room
//!   share it.
//!
//! Per walk ([`SensorVariety`]): the exposure (auto-exposure target and drift), white balance,
//! blur and motion blur, vignetting, read and shot noise, depth noise level, holes and
//! speckle, each range documented on its constant.

use glass_geometry::Intrinsics;
use rand::Rng;

/// Stream of the wide room layouts (`[STREAM_WIDE_SCENE, room]`).
pub(crate) const STREAM_WIDE_SCENE: u64 = 11;
/// Stream of the wide per-room camera intrinsics (`[STREAM_WIDE_CAMERA, room]`).
pub(crate) const STREAM_WIDE_CAMERA: u64 = 12;
/// Stream of the wide per-walk sensors (`[STREAM_WIDE_SENSOR, room, walk]`).
pub(crate) const STREAM_WIDE_SENSOR: u64 = 13;

/// How much rooms, cameras and sensors vary (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Variety {
    /// Today's renderer, byte for byte (the bundled models' data).
    #[default]
    Narrow,
    /// Domain randomisation: wider rooms, materials, lights, cameras and sensors.
    Wide,
}

impl Variety {
    pub fn name(self) -> &'static str {
        match self {
            Variety::Narrow => "narrow",
            Variety::Wide => "wide",
        }
    }
}

/// Room width and depth (metres): 3 m is a small bedroom or office in which a hand-held
/// walk still finds free space; 8.5 m an open-plan office or a large living room, where most
/// walls are beyond the Kinect's 4-5 m range.
pub const WIDE_ROOM_SIDE_M: std::ops::Range<f32> = 3.0..8.5;
/// Room height (metres): a low 2.3 m ceiling to a 3.4 m loft.
pub const WIDE_ROOM_HEIGHT_M: std::ops::Range<f32> = 2.3..3.4;
/// Focal length fx = fy at 640x480 (pixels): horizontal fields of view from 67 to 53 degrees.
pub const WIDE_FOCAL_PX: std::ops::Range<f64> = 480.0..640.0;
/// Largest offset of the principal point from the image centre at 640x480 (pixels, each axis).
pub const WIDE_PRINCIPAL_JITTER_PX: f64 = 6.0;
/// Colour temperature of a room's lamps (kelvin): warm incandescent (2700 K) to daylight
/// LED (6500 K).
pub const WIDE_LIGHT_KELVIN: std::ops::Range<f32> = 2700.0..6500.0;
/// Total lamp power of a room of 25 m^2, in the scene's units (the narrow rooms have 5-9); it
/// scales with sqrt(floor area / 25 m^2). Auto-exposure brings most frames back to mid-grey,
/// so this mostly varies the contrast between lamp-lit and ambient-lit surfaces.
pub const WIDE_LIGHT_POWER: std::ops::Range<f32> = 3.0..12.0;
/// Ambient (indirect) light (narrow: 0.18-0.3): 0.06 leaves corners away from lamps dark,
/// 0.45 is a room with flat, diffuse light where shadows almost vanish.
pub const WIDE_AMBIENT: std::ops::Range<f32> = 0.06..0.45;

/// The intrinsics of room `room` of `seed` for a `width x height` image under `variety`:
/// the narrow ones are `narrow` (the configuration's, the same for every room); the wide ones
/// are drawn per room at 640x480 and scaled to the image size.
pub fn room_intrinsics(
    variety: Variety,
    narrow: Intrinsics,
    seed: u64,
    room: u32,
    width: usize,
    height: usize,
) -> Intrinsics {
    match variety {
        Variety::Narrow => narrow,
        Variety::Wide => {
            let mut rng = super::stream_rng(seed, &[STREAM_WIDE_CAMERA, room as u64]);
            let focal = rng.random_range(WIDE_FOCAL_PX);
            let j = WIDE_PRINCIPAL_JITTER_PX;
            let (dx, dy) = (rng.random_range(-j..=j), rng.random_range(-j..=j));
            let at_640 = Intrinsics {
                fx: focal,
                fy: focal,
                cx: 320.0 + dx,
                cy: 240.0 + dy,
            };
            scale_intrinsics(&at_640, width, height)
        }
    }
}

/// Intrinsics of a 640x480 camera for a `width x height` image of the same field of view
/// (horizontally; pixels stay square): focal lengths scale with width / 640 and the principal
/// point keeps its place in pixel-centre coordinates. 640x480 is returned unchanged.
pub fn scale_intrinsics(k640: &Intrinsics, width: usize, height: usize) -> Intrinsics {
    if (width, height) == (640, 480) {
        return *k640;
    }
    let s = width as f64 / 640.0;
    let sy = height as f64 / 480.0;
    Intrinsics {
        fx: k640.fx * s,
        fy: k640.fy * s,
        cx: (k640.cx + 0.5) * s - 0.5,
        cy: (k640.cy + 0.5) * sy - 0.5,
    }
}

/// The sensor of one walk: what [`super::noise::SensorModel`] varies between walks. The
/// [`Default`] is the narrow sensor (every walk alike but for its random drifts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorVariety {
    /// Scale of the exposure drift's amplitude (narrow 1: +-0.3 EV).
    pub exposure_drift_scale: f32,
    /// Mean linear luminance auto-exposure aims at (narrow 0.2).
    pub exposure_target: f32,
    /// Linear gains of the red, green and blue channels (white balance; narrow 1, 1, 1).
    pub white_balance: [f32; 3],
    /// Mean Gaussian blur sigma (px, optics; narrow: drawn in 0.6-0.8).
    pub blur_mean_px: Option<f32>,
    /// Largest extra horizontal blur sigma from camera motion (px; vertical: 0.4x of it).
    pub motion_blur_px: f32,
    /// Brightness lost in the image corners (narrow 0.25).
    pub vignetting: f32,
    /// Read-noise sigma (share of full scale; narrow 0.006).
    pub read_noise: f32,
    /// Shot-noise variance at full scale (narrow 0.0003).
    pub shot_noise: f32,
    /// Scale of the Kinect axial depth noise (narrow 1).
    pub depth_noise_scale: f32,
    /// Threshold of the blob-hole mask (above it: no depth; narrow 0.965, about 1 % of pixels).
    pub hole_threshold: f32,
    /// Share of pixels with no depth at random (narrow 0.002).
    pub speckle: f32,
}

impl Default for SensorVariety {
    fn default() -> Self {
        Self {
            exposure_drift_scale: 1.0,
            exposure_target: 0.2,
            white_balance: [1.0; 3],
            blur_mean_px: None,
            motion_blur_px: 0.0,
            vignetting: 0.25,
            read_noise: 0.006,
            shot_noise: 0.0003,
            depth_noise_scale: 1.0,
            hole_threshold: 0.965,
            speckle: 0.002,
        }
    }
}

/// Exposure drift scale: 0.5x (+-0.15 EV, a camera with locked exposure) to 2.5x (+-0.75 EV,
/// an auto-exposure that hunts).
pub const WIDE_EXPOSURE_DRIFT: std::ops::Range<f32> = 0.5..2.5;
/// Auto-exposure target: 0.11 (under-exposed, dark frames) to 0.32 (over-exposed, lamps and
/// white walls clip).
pub const WIDE_EXPOSURE_TARGET: std::ops::Range<f32> = 0.11..0.32;
/// Red and blue gains relative to green, log2: +-0.3 (+-23 %), a camera balanced for the
/// wrong light (tungsten vs daylight is about that).
pub const WIDE_WHITE_BALANCE_LOG2: f32 = 0.3;
/// Mean optical blur sigma (px): a sharp 0.4 to a soft 1.3 (narrow 0.6-0.8).
pub const WIDE_BLUR_PX: std::ops::Range<f32> = 0.4..1.3;
/// Largest motion blur sigma (px): 0 (a still camera) to 2 (a quick pan at 1/30 s).
pub const WIDE_MOTION_BLUR_PX: std::ops::Range<f32> = 0.0..2.0;
/// Vignetting: 0.1 (a good lens) to 0.45 (a phone's wide lens, uncorrected).
pub const WIDE_VIGNETTING: std::ops::Range<f32> = 0.1..0.45;
/// Read-noise sigma: 0.003 (a bright, clean sensor) to 0.015 (high gain in a dim room).
pub const WIDE_READ_NOISE: std::ops::Range<f32> = 0.003..0.015;
/// Shot-noise variance at full scale: 0.0001 to 0.001.
pub const WIDE_SHOT_NOISE: std::ops::Range<f32> = 0.0001..0.001;
/// Depth noise scale: 0.7x to 2x Nguyen et al.'s Kinect v1 model (a good unit to a worn one,
/// or a noisier stereo sensor).
pub const WIDE_DEPTH_NOISE: std::ops::Range<f32> = 0.7..2.0;
/// Blob-hole threshold: 0.94 (about 4 % of the image in holes) to 0.985 (about 0.3 %).
pub const WIDE_HOLE_THRESHOLD: std::ops::Range<f32> = 0.94..0.985;
/// Speckle (random missing pixels): 0.1 % to 1 %.
pub const WIDE_SPECKLE: std::ops::Range<f32> = 0.001..0.01;

impl SensorVariety {
    /// The sensor of walk `sequence` of room `room` of `seed` under `variety`.
    pub fn draw(variety: Variety, seed: u64, room: u32, sequence: u32) -> Self {
        if variety == Variety::Narrow {
            return Self::default();
        }
        let mut rng = super::stream_rng(seed, &[STREAM_WIDE_SENSOR, room as u64, sequence as u64]);
        let wb = WIDE_WHITE_BALANCE_LOG2;
        let (red, blue) = (rng.random_range(-wb..=wb), rng.random_range(-wb..=wb));
        Self {
            exposure_drift_scale: rng.random_range(WIDE_EXPOSURE_DRIFT),
            exposure_target: rng.random_range(WIDE_EXPOSURE_TARGET),
            white_balance: [red.exp2(), 1.0, blue.exp2()],
            blur_mean_px: Some(rng.random_range(WIDE_BLUR_PX)),
            motion_blur_px: rng.random_range(WIDE_MOTION_BLUR_PX),
            vignetting: rng.random_range(WIDE_VIGNETTING),
            read_noise: rng.random_range(WIDE_READ_NOISE),
            shot_noise: rng.random_range(WIDE_SHOT_NOISE),
            depth_noise_scale: rng.random_range(WIDE_DEPTH_NOISE),
            hole_threshold: rng.random_range(WIDE_HOLE_THRESHOLD),
            speckle: rng.random_range(WIDE_SPECKLE),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wide_intrinsics_stay_in_range_and_narrow_ones_are_the_configured() {
        let k = Intrinsics::KINECT_V1;
        assert_eq!(room_intrinsics(Variety::Narrow, k, 3, 7, 640, 480), k);
        let mut focals = Vec::new();
        for room in 0..300 {
            let w = room_intrinsics(Variety::Wide, k, 5000, room, 640, 480);
            assert_eq!(w.fx, w.fy);
            assert!(WIDE_FOCAL_PX.contains(&w.fx), "{w:?}");
            let j = WIDE_PRINCIPAL_JITTER_PX;
            assert!(
                (w.cx - 320.0).abs() <= j && (w.cy - 240.0).abs() <= j,
                "{w:?}"
            );
            // At half the size: the same field of view.
            let half = room_intrinsics(Variety::Wide, k, 5000, room, 320, 240);
            assert!((half.fx - w.fx / 2.0).abs() < 1e-9);
            assert!((half.cx - ((w.cx + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
            focals.push(w.fx);
        }
        focals.sort_by(f64::total_cmp);
        // The draws fill the range, not one corner of it.
        assert!(focals[0] < 490.0 && focals[299] > 630.0, "{focals:?}");
    }

    #[test]
    fn wide_sensors_stay_in_range_and_differ_between_walks() {
        assert_eq!(
            SensorVariety::draw(Variety::Narrow, 1, 2, 3),
            SensorVariety::default()
        );
        let draws: Vec<SensorVariety> = (0..200)
            .map(|i| SensorVariety::draw(Variety::Wide, 9, i / 3, i % 3))
            .collect();
        for s in &draws {
            assert!(WIDE_EXPOSURE_TARGET.contains(&s.exposure_target));
            assert!(WIDE_EXPOSURE_DRIFT.contains(&s.exposure_drift_scale));
            let limit = WIDE_WHITE_BALANCE_LOG2.exp2() + 1e-6;
            assert!(s
                .white_balance
                .iter()
                .all(|&g| g <= limit && g >= 1.0 / limit));
            assert!(s.blur_mean_px.is_some_and(|b| WIDE_BLUR_PX.contains(&b)));
            assert!(WIDE_MOTION_BLUR_PX.contains(&s.motion_blur_px));
            assert!(WIDE_DEPTH_NOISE.contains(&s.depth_noise_scale));
            assert!(WIDE_HOLE_THRESHOLD.contains(&s.hole_threshold));
            assert!(WIDE_SPECKLE.contains(&s.speckle));
        }
        assert_ne!(draws[0], draws[1]);
        assert_eq!(draws[4], SensorVariety::draw(Variety::Wide, 9, 1, 1));
    }

    #[test]
    fn scaling_640x480_is_the_identity() {
        let k = Intrinsics::KINECT_V1;
        assert_eq!(scale_intrinsics(&k, 640, 480), k);
        let quarter = scale_intrinsics(&k, 160, 120);
        assert_eq!(
            (quarter.fx, quarter.cx, quarter.cy),
            (146.25, 79.625, 59.625)
        );
    }
}
