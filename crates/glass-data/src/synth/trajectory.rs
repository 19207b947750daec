//! Hand-held camera trajectories: a person walking slowly through the room, pointing the
//! camera at furniture and posters.
//!
//! Waypoints (free camera positions 1.1-1.7 m high, each with a look direction towards a
//! visible point of interest 1-4 m away) are joined by Catmull-Rom splines. Frames are then
//! spaced along the spline so that each step moves about [`STEP_M`] (times a slowly varying
//! walking speed, 0.7x-1.3x) and turns at most [`STEP_RAD`] (times the same factor), as a
//! 7-Scenes-like hand-held Kinect does (about 0.5-1 cm and well under 1 degree per frame). A
//! small smooth roll and hand shake are added. Every frame is checked: the camera stands in
//! free space and a coarse depth render sees content beyond 0.8 m, never a wall at 5 cm.
//!
//! [`WalkPlan`] says how the walks of one room relate: each roams from its own random start
//! (two walks of a room then mostly view different walls), or all tour the same few stations
//! of the room, so that a held-out walk views what the training walks viewed, as the sequences
//! of one 7-Scenes scene do.

use std::f32::consts::TAU;

use glass_geometry::{Intrinsics, Se3};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::layout::{camera_position_is_free, CAMERA_CLEARANCE_M};
use super::math::{M3, V3};
use super::render::{render_depth, RenderCamera};
use super::scene::Scene;

/// Nominal camera translation per frame (metres).
pub const STEP_M: f32 = 0.0075;
/// Nominal largest turn of the look direction per frame (radians, 0.6 degrees).
pub const STEP_RAD: f32 = 0.6 * std::f32::consts::PI / 180.0;
/// Coarse view checks use a depth render this many times smaller than the image.
const VIEW_CHECK_DOWNSCALE: usize = 20;
/// A view is accepted when its median depth is at least this (metres)...
const VIEW_MIN_MEDIAN_DEPTH_M: f32 = 0.8;
/// ... and at most this share of its pixels are nearer than 0.5 m.
const VIEW_MAX_NEAR_SHARE: f32 = 0.1;
const ATTEMPTS: u64 = 12;

/// The camera poses of one sequence and how well they passed the checks.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// One camera-to-world pose per frame (camera frame: x right, y down, z forward).
    pub camera_to_world: Vec<Se3>,
    /// Frames whose view or position failed the checks (0 unless every attempt failed).
    pub failed_frames: usize,
}

/// What the trajectory needs to know about the camera.
#[derive(Debug, Clone, Copy)]
pub struct CameraModel {
    pub intrinsics: Intrinsics,
    pub width: usize,
    pub height: usize,
}

/// How the walks of one room relate (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WalkPlan {
    /// Each walk starts at its own random place and roams from there.
    #[default]
    Roaming,
    /// Every walk of a room goes back and forth along the same [`TOUR_STATIONS`] stations
    /// (positions with a look direction, drawn once per room), from a random station in a
    /// random direction, each visit moved by up to [`TOUR_JITTER_M`] and turned by up to
    /// [`TOUR_JITTER_DEG`]. With walks of 500 frames, a third walk's nearest similar views
    /// were 4-7 cm from the first two walks' (median, 4 rooms; README).
    SharedTour,
}

/// Stations of a room's tour ([`WalkPlan::SharedTour`]), 0.5-1.1 m apart.
pub const TOUR_STATIONS: usize = 4;
/// Largest horizontal offset of a station visit from the station (metres).
pub const TOUR_JITTER_M: f32 = 0.15;
/// Largest turn of a station visit's look direction about the vertical (degrees).
pub const TOUR_JITTER_DEG: f32 = 10.0;

/// A roaming trajectory ([`WalkPlan::Roaming`]): [`hand_held_with`] with the default plan.
pub fn hand_held(
    scene: &Scene,
    camera: CameraModel,
    frames: usize,
    seed: u64,
    scene_index: u32,
    sequence: u32,
) -> Trajectory {
    hand_held_with(
        scene,
        camera,
        frames,
        seed,
        scene_index,
        sequence,
        WalkPlan::Roaming,
    )
}

/// A trajectory of `frames` poses for sequence `sequence` of scene `scene_index` of `seed`.
/// Deterministic; tries up to 12 random paths and keeps the first whose every frame passes
/// the checks (else the one with the fewest failures). A room whose tour has fewer than two
/// stations (no free room to move) roams instead.
pub fn hand_held_with(
    scene: &Scene,
    camera: CameraModel,
    frames: usize,
    seed: u64,
    scene_index: u32,
    sequence: u32,
    plan: WalkPlan,
) -> Trajectory {
    let tour = match plan {
        WalkPlan::Roaming => None,
        WalkPlan::SharedTour => Some(room_tour(scene, seed, scene_index)).filter(|t| t.len() >= 2),
    };
    let mut best: Option<Trajectory> = None;
    for attempt in 0..ATTEMPTS {
        let mut rng = super::stream_rng(
            seed,
            &[
                super::STREAM_TRAJECTORY,
                scene_index as u64,
                sequence as u64,
                attempt,
            ],
        );
        let poses = attempt_path(scene, frames, tour.as_deref(), &mut rng);
        let failed = poses
            .iter()
            .filter(|pose| !frame_is_good(scene, camera, pose))
            .count();
        let candidate = Trajectory {
            camera_to_world: poses,
            failed_frames: failed,
        };
        if failed == 0 {
            return candidate;
        }
        if best.as_ref().is_none_or(|b| failed < b.failed_frames) {
            best = Some(candidate);
        }
    }
    best.unwrap_or(Trajectory {
        camera_to_world: Vec::new(),
        failed_frames: frames,
    })
}

/// A camera position and the direction it looks in (unit).
#[derive(Debug, Clone, Copy)]
struct Waypoint {
    position: V3,
    look: V3,
}

/// One random path of `frames` poses (unchecked): roaming, or along `tour`'s stations.
fn attempt_path(
    scene: &Scene,
    frames: usize,
    tour: Option<&[Waypoint]>,
    rng: &mut ChaCha8Rng,
) -> Vec<Se3> {
    let speed = SmoothNoise::new(rng, 1, 0.3, 120.0..300.0);
    // Cumulative "step budget" of each frame: frame f sits at sum of speed factors before it.
    let mut budget = Vec::with_capacity(frames);
    let mut total = 0.0f32;
    for f in 0..frames {
        budget.push(total);
        total += 1.0 + speed.scalar(f as f32);
    }
    let mut visits = tour.map(|stations| TourVisits::new(stations, rng));
    let mut waypoints = vec![match visits.as_mut() {
        Some(v) => v.next(scene, None, rng),
        None => first_waypoint(scene, rng),
    }];
    let mut table = DenseTable::default();
    while table.total() <= total + 1.0 {
        let last = *waypoints.last().unwrap_or(&waypoints[0]);
        waypoints.push(match visits.as_mut() {
            Some(v) => v.next(scene, Some(&last), rng),
            None => next_waypoint(scene, &last, rng),
        });
        table = DenseTable::build(&waypoints);
    }
    let roll = SmoothNoise::new(rng, 2, 2.5f32.to_radians(), 150.0..400.0);
    let shake_rot = SmoothNoise::new(rng, 3, 0.25f32.to_radians(), 20.0..60.0);
    let shake_pos = SmoothNoise::new(rng, 3, 0.002, 15.0..45.0);
    budget
        .iter()
        .enumerate()
        .map(|(f, &b)| {
            let (position, look) = table.evaluate(&waypoints, b);
            let t = f as f32;
            let position = position + shake_pos.vector(t);
            let look_to_world = look_at(look, roll.scalar(t));
            let jitter = shake_rot.vector(t);
            let jitter = Rotation3::new(Vector3::new(
                jitter.x as f64,
                jitter.y as f64,
                jitter.z as f64,
            ));
            Se3::new(
                look_to_world * jitter,
                Vector3::new(position.x as f64, position.y as f64, position.z as f64),
            )
        })
        .collect()
}

/// A free position with a visible target (falls back to the room centre).
fn first_waypoint(scene: &Scene, rng: &mut ChaCha8Rng) -> Waypoint {
    let s = scene.room_size_m;
    for _ in 0..400 {
        let p = V3::new(
            rng.random_range(0.0..s.x),
            rng.random_range(0.0..s.y),
            rng.random_range(1.1..1.7f32).min(s.z - 0.4),
        );
        if !camera_position_is_free(scene, p, CAMERA_CLEARANCE_M) {
            continue;
        }
        if let Some(look) = pick_look(scene, p, None, rng) {
            return Waypoint { position: p, look };
        }
    }
    let centre = V3::new(s.x / 2.0, s.y / 2.0, 1.4);
    Waypoint {
        position: centre,
        look: V3::new(1.0, 0.0, -0.3).normalized(),
    }
}

/// A waypoint 0.5-1.1 m from `from` along a free segment, looking at a new target at most
/// 60 degrees from the current look; or, failing that, a turn on the spot.
fn next_waypoint(scene: &Scene, from: &Waypoint, rng: &mut ChaCha8Rng) -> Waypoint {
    for _ in 0..60 {
        let heading = rng.random_range(0.0..TAU);
        let length = rng.random_range(0.5..1.1f32);
        let p = from.position
            + V3::new(
                heading.cos() * length,
                heading.sin() * length,
                rng.random_range(-0.15..0.15),
            );
        let p = V3::new(
            p.x,
            p.y,
            p.z.clamp(1.1, (scene.room_size_m.z - 0.4).max(1.1)),
        );
        if !segment_is_free(scene, from.position, p) {
            continue;
        }
        if let Some(look) = pick_look(scene, p, Some(from.look), rng) {
            return Waypoint { position: p, look };
        }
    }
    let look = pick_look(scene, from.position, Some(from.look), rng).unwrap_or(from.look);
    Waypoint {
        position: from.position,
        look,
    }
}

/// The stations of scene `scene_index`'s tour: the same for every walk of the room (its
/// stream has no sequence key). Consecutive stations are joined by free segments, so a walk
/// can go back and forth along them; building stops early where no next station is found.
fn room_tour(scene: &Scene, seed: u64, scene_index: u32) -> Vec<Waypoint> {
    let mut rng = super::stream_rng(seed, &[super::STREAM_TOUR, scene_index as u64]);
    let mut tour = vec![first_waypoint(scene, &mut rng)];
    while tour.len() < TOUR_STATIONS {
        let last = tour[tour.len() - 1];
        let next = next_waypoint(scene, &last, &mut rng);
        if (next.position - last.position).norm() < 0.25 {
            break; // a turn on the spot: the room has no free segment from here
        }
        tour.push(next);
    }
    tour
}

/// A walk's visits of a tour: back and forth along the stations (0, 1, .., n-1, n-2, .., 0,
/// 1, ..), from a random station in a random direction.
struct TourVisits<'a> {
    stations: &'a [Waypoint],
    index: usize,
    forward: bool,
}

impl<'a> TourVisits<'a> {
    fn new(stations: &'a [Waypoint], rng: &mut ChaCha8Rng) -> Self {
        TourVisits {
            stations,
            index: rng.random_range(0..stations.len()),
            forward: rng.random_bool(0.5),
        }
    }

    /// The next visit: the current station moved and turned a little (where the move keeps
    /// the position and the segment from `previous` free), then one station on.
    fn next(
        &mut self,
        scene: &Scene,
        previous: Option<&Waypoint>,
        rng: &mut ChaCha8Rng,
    ) -> Waypoint {
        let station = self.stations[self.index];
        let last = self.stations.len() - 1;
        if (self.forward && self.index == last) || (!self.forward && self.index == 0) {
            self.forward = !self.forward;
        }
        self.index = if self.forward {
            self.index + 1
        } else {
            self.index - 1
        };
        let offset = V3::new(
            rng.random_range(-TOUR_JITTER_M..TOUR_JITTER_M),
            rng.random_range(-TOUR_JITTER_M..TOUR_JITTER_M),
            rng.random_range(-0.05..0.05),
        );
        let yaw = rng
            .random_range(-TOUR_JITTER_DEG..TOUR_JITTER_DEG)
            .to_radians();
        let (sin, cos) = yaw.sin_cos();
        let l = station.look;
        let look = V3::new(cos * l.x - sin * l.y, sin * l.x + cos * l.y, l.z).normalized();
        let moved = station.position + offset;
        let free = match previous {
            Some(p) => segment_is_free(scene, p.position, moved),
            None => camera_position_is_free(scene, moved, CAMERA_CLEARANCE_M),
        };
        Waypoint {
            position: if free { moved } else { station.position },
            look,
        }
    }
}

fn segment_is_free(scene: &Scene, a: V3, b: V3) -> bool {
    let n = ((b - a).norm() / 0.05).ceil().max(1.0) as usize;
    (0..=n).all(|i| {
        let p = a + (b - a) * (i as f32 / n as f32);
        camera_position_is_free(scene, p, CAMERA_CLEARANCE_M)
    })
}

/// A unit look direction from `p` to a random visible point of interest 1-4 m away, not
/// steeper than about 50 degrees, within 60 degrees of `previous`.
fn pick_look(scene: &Scene, p: V3, previous: Option<V3>, rng: &mut ChaCha8Rng) -> Option<V3> {
    let n = scene.interest_points_m.len();
    if n == 0 {
        return None;
    }
    let start = rng.random_range(0..n);
    let cos_max_turn = 60f32.to_radians().cos();
    (0..n).find_map(|k| {
        let target = scene.interest_points_m[(start + k) % n];
        let to = target - p;
        let distance = to.norm();
        if !(1.0..=4.0).contains(&distance) {
            return None;
        }
        let look = to * (1.0 / distance);
        if look.z.abs() > 0.77 || previous.is_some_and(|prev| prev.dot(look) < cos_max_turn) {
            return None;
        }
        let hit = scene.intersect(p, look)?;
        (hit.t >= 0.85 * distance - 0.05).then_some(look)
    })
}

/// The camera-to-world rotation looking along `look` (unit) with world z up, rolled by
/// `roll_rad` about the optical axis. Camera frame: x right, y down, z forward.
fn look_at(look: V3, roll_rad: f32) -> Rotation3<f64> {
    let right = look.cross(V3::Z).normalized();
    let right = if right.norm() < 0.5 {
        V3::new(1.0, 0.0, 0.0)
    } else {
        right
    };
    let down = look.cross(right);
    let m = M3::from_columns(right, down, look);
    let to_f64 = |v: V3| Vector3::new(v.x as f64, v.y as f64, v.z as f64);
    let r = Matrix3::from_columns(&[
        to_f64(m.column(0)),
        to_f64(m.column(1)),
        to_f64(m.column(2)),
    ]);
    let base = glass_geometry::se3::nearest_rotation(&r);
    base * Rotation3::from_axis_angle(&Vector3::z_axis(), roll_rad as f64)
}

/// Whether a pose stands in free space and sees content beyond 0.8 m.
pub fn frame_is_good(scene: &Scene, camera: CameraModel, camera_to_world: &Se3) -> bool {
    let t = camera_to_world.translation;
    let position = V3::new(t.x as f32, t.y as f32, t.z as f32);
    if !camera_position_is_free(scene, position, CAMERA_CLEARANCE_M * 0.6) {
        return false;
    }
    let coarse = RenderCamera {
        intrinsics: camera.intrinsics,
        width: camera.width,
        height: camera.height,
        camera_to_world: *camera_to_world,
    }
    .downscaled(VIEW_CHECK_DOWNSCALE);
    let mut depth = render_depth(scene, &coarse);
    if depth.iter().any(|&d| d <= 0.0) {
        return false;
    }
    let near = depth.iter().filter(|&&d| d < 0.5).count() as f32 / depth.len() as f32;
    depth.sort_by(|a, b| a.total_cmp(b));
    depth[depth.len() / 2] >= VIEW_MIN_MEDIAN_DEPTH_M && near <= VIEW_MAX_NEAR_SHARE
}

/// The spline densely sampled, with the cumulative step budget at each sample.
#[derive(Debug, Default)]
struct DenseTable {
    /// (segment index, spline parameter in [0, 1], cumulative budget).
    samples: Vec<(usize, f32, f32)>,
}

const SAMPLES_PER_SEGMENT: usize = 128;

impl DenseTable {
    fn build(waypoints: &[Waypoint]) -> DenseTable {
        let mut samples = vec![(0, 0.0, 0.0)];
        let mut previous = spline(waypoints, 0, 0.0);
        let mut budget = 0.0;
        for segment in 0..waypoints.len().saturating_sub(1) {
            for k in 1..=SAMPLES_PER_SEGMENT {
                let t = k as f32 / SAMPLES_PER_SEGMENT as f32;
                let current = spline(waypoints, segment, t);
                let moved = (current.0 - previous.0).norm() / STEP_M;
                let turned = current.1.dot(previous.1).clamp(-1.0, 1.0).acos() / STEP_RAD;
                budget += moved.max(turned);
                samples.push((segment, t, budget));
                previous = current;
            }
        }
        DenseTable { samples }
    }

    fn total(&self) -> f32 {
        self.samples.last().map_or(0.0, |s| s.2)
    }

    /// Position and look direction where the cumulative budget reaches `budget`.
    fn evaluate(&self, waypoints: &[Waypoint], budget: f32) -> (V3, V3) {
        let i = self
            .samples
            .partition_point(|s| s.2 < budget)
            .clamp(1, self.samples.len() - 1);
        let (a, b) = (self.samples[i - 1], self.samples[i]);
        let w = if b.2 > a.2 {
            ((budget - a.2) / (b.2 - a.2)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        // Interpolate the spline parameter (a's parameter restarts at 0 in b's segment).
        let (segment, t) = if a.0 == b.0 {
            (b.0, a.1 + (b.1 - a.1) * w)
        } else {
            (b.0, b.1 * w)
        };
        spline(waypoints, segment, t)
    }
}

/// Uniform Catmull-Rom through the waypoints: position and unit look direction on segment
/// `segment` (between waypoints `segment` and `segment + 1`) at parameter `t` in [0, 1].
fn spline(w: &[Waypoint], segment: usize, t: f32) -> (V3, V3) {
    let n = w.len();
    if n == 1 {
        return (w[0].position, w[0].look);
    }
    let at = |i: isize| w[i.clamp(0, n as isize - 1) as usize];
    let i = segment as isize;
    let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
    let position = catmull_rom(p0.position, p1.position, p2.position, p3.position, t);
    let look = catmull_rom(p0.look, p1.look, p2.look, p3.look, t).normalized();
    (position, look)
}

fn catmull_rom(p0: V3, p1: V3, p2: V3, p3: V3, t: f32) -> V3 {
    let (t2, t3) = (t * t, t * t * t);
    (p1 * 2.0
        + (p2 - p0) * t
        + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * t2
        + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * t3)
        * 0.5
}

/// A smooth random function of the frame index: per component, a sum of two sines with
/// random periods (frames) and phases, scaled to about `amplitude`.
struct SmoothNoise {
    /// Per component: (amplitude, angular frequency per frame, phase) of two sines.
    terms: Vec<[(f32, f32, f32); 2]>,
}

impl SmoothNoise {
    fn new(
        rng: &mut ChaCha8Rng,
        components: usize,
        amplitude: f32,
        periods: std::ops::Range<f32>,
    ) -> Self {
        let terms = (0..components)
            .map(|_| {
                let mut term = || {
                    (
                        amplitude * 0.5 * rng.random_range(0.6..1.0f32),
                        TAU / rng.random_range(periods.clone()),
                        rng.random_range(0.0..TAU),
                    )
                };
                [term(), term()]
            })
            .collect();
        SmoothNoise { terms }
    }

    fn component(&self, c: usize, t: f32) -> f32 {
        self.terms.get(c).map_or(0.0, |terms| {
            terms
                .iter()
                .map(|(a, w, phi)| a * (w * t + phi).sin())
                .sum()
        })
    }

    fn scalar(&self, t: f32) -> f32 {
        self.component(0, t)
    }

    fn vector(&self, t: f32) -> V3 {
        V3::new(
            self.component(0, t),
            self.component(1, t),
            self.component(2, t),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::layout::{random_scene_with_detail, SceneDetail};

    fn random_scene(seed: u64, index: u32) -> Scene {
        random_scene_with_detail(seed, index, SceneDetail::PREVIEW)
    }

    fn camera() -> CameraModel {
        CameraModel {
            intrinsics: Intrinsics::KINECT_V1,
            width: 640,
            height: 480,
        }
    }

    #[test]
    fn steps_are_hand_held_and_views_see_content() {
        for scene_index in 0..3 {
            let scene = random_scene(3, scene_index);
            let trajectory = hand_held(&scene, camera(), 200, 3, scene_index, 0);
            assert_eq!(trajectory.camera_to_world.len(), 200);
            assert_eq!(trajectory.failed_frames, 0, "scene {scene_index}");
            let poses = &trajectory.camera_to_world;
            let steps: Vec<f64> = poses
                .windows(2)
                .map(|w| w[0].translation_error_m(&w[1]))
                .collect();
            let turns: Vec<f64> = poses
                .windows(2)
                .map(|w| w[0].rotation_error_deg(&w[1]))
                .collect();
            let mean_step = steps.iter().sum::<f64>() / steps.len() as f64;
            let max_step = steps.iter().cloned().fold(0.0, f64::max);
            let max_turn = turns.iter().cloned().fold(0.0, f64::max);
            assert!(
                (0.003..=0.01).contains(&mean_step),
                "scene {scene_index}: mean step {mean_step} m"
            );
            assert!(
                max_step < 0.013,
                "scene {scene_index}: max step {max_step} m"
            );
            assert!(
                max_turn < 1.0,
                "scene {scene_index}: max turn {max_turn} deg"
            );
        }
    }

    /// For each pose of `held_out`, the distance to the nearest pose of `seen` whose optical
    /// axis is within 15 degrees (infinite where none is).
    fn nearest_similar_view_m(held_out: &[Se3], seen: &[Se3]) -> Vec<f64> {
        let axis = |p: &Se3| p.rotation * Vector3::z();
        held_out
            .iter()
            .map(|h| {
                seen.iter()
                    .filter(|s| axis(h).dot(&axis(s)) >= 15f64.to_radians().cos())
                    .map(|s| (h.translation - s.translation).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    }

    #[test]
    fn walks_of_a_shared_tour_view_what_the_other_walks_view() {
        for scene_index in 0..2 {
            let scene = random_scene(1000, scene_index);
            let walk = |sequence, plan| {
                hand_held_with(&scene, camera(), 500, 1000, scene_index, sequence, plan)
            };
            let (a, b) = (walk(0, WalkPlan::SharedTour), walk(2, WalkPlan::SharedTour));
            assert_eq!(a.failed_frames + b.failed_frames, 0, "scene {scene_index}");
            assert_ne!(a.camera_to_world, b.camera_to_world);
            let tour = median(nearest_similar_view_m(
                &b.camera_to_world,
                &a.camera_to_world,
            ));
            assert!(tour < 0.25, "scene {scene_index}: median {tour} m");
            let max_turn = a
                .camera_to_world
                .windows(2)
                .map(|w| w[0].rotation_error_deg(&w[1]))
                .fold(0.0, f64::max);
            assert!(
                max_turn < 1.0,
                "scene {scene_index}: max turn {max_turn} deg"
            );
            // Roaming walks of the same room are the contrast (printed, not asserted: two
            // random walks may meet).
            let (c, d) = (walk(0, WalkPlan::Roaming), walk(2, WalkPlan::Roaming));
            let roam = median(nearest_similar_view_m(
                &d.camera_to_world,
                &c.camera_to_world,
            ));
            eprintln!("scene {scene_index}: nearest similar view, median: shared tour {tour:.3} m, roaming {roam:.3} m");
        }
    }

    #[test]
    fn trajectories_are_deterministic_per_sequence() {
        let scene = random_scene(9, 0);
        let a = hand_held(&scene, camera(), 30, 9, 0, 1);
        let b = hand_held(&scene, camera(), 30, 9, 0, 1);
        let c = hand_held(&scene, camera(), 30, 9, 0, 2);
        assert_eq!(a.camera_to_world, b.camera_to_world);
        assert_ne!(a.camera_to_world, c.camera_to_world);
    }
}
