//! The glass engine between the files and the network, shared by the `glass` commands, the
//! benches and the tests:
//!
//! - [`pipeline`]: the network input of an image and a cloud, registration of a pair (network
//!   matches -> PnP-RANSAC -> `cloud_to_camera`) and the paper's metrics of a pair;
//! - [`guided`]: pose-guided re-matching after the first PnP-RANSAC (`matching.guided`);
//! - [`sample`]: a benchmark pair as a training sample (input, ground truth, augmentation);
//! - [`schedule`]: the pair order, sample seeds and learning rate of every epoch;
//! - [`prefetch`]: samples built by a worker thread ahead of the step;
//! - [`run`]: a training run with its run folder (checkpoints, optimiser state, log, resume),
//!   validated every epoch with the paper's metrics; [`log`]: its `log.csv` and curves;
//! - [`reliability`]: the calibrated success probability of a registration (P(RMSE < 0.1 m)
//!   from its inliers, scores and pose spread), stored in the checkpoint;
//! - [`overfit`]: the one-pair learning curve of the reference training fixture.
//!
//! One optimisation step is `glass_model::step::gradients` and `glass_model::optim::Adam`.
//!
//! One registration: an image and a cloud through the network and PnP-RANSAC (random weights
//! here, so the pose means nothing; `glass_model::checkpoint::load` reads trained ones):
//!
//! ```
//! use glass_geometry::Intrinsics;
//! use glass_model::{Matr, MatrConfig};
//! use glass_train::pipeline::{network_input, pnp_options, register};
//!
//! let config = MatrConfig::preset("tiny-glass")?;
//! let model = Matr::new(&config, tch::Device::Cpu, 0)?;
//! let p = &config.model.patches;
//! let (w, h) = (p.image_width as u32, p.image_height as u32);
//! let image = image::RgbImage::from_fn(w, h, |u, v| image::Rgb([(3 * u) as u8, (5 * v) as u8, 90]));
//! // A wall 2 m in front of the camera, a point every 5 cm (metres, cloud frame).
//! let cloud: Vec<[f32; 3]> = (0..40)
//!     .flat_map(|i| (0..30).map(move |j| [i as f32 * 0.05 - 1.0, j as f32 * 0.05 - 0.75, 2.0]))
//!     .collect();
//! let k = Intrinsics::new(117.0, 117.0, 63.5, 47.5)?;
//! let (_, input) = network_input(&image, &cloud, &config, tch::Device::Cpu)?;
//! let registration = tch::no_grad(|| register(&model, &input, &k, &pnp_options(false, 0, None)))?;
//! let c = &registration.correspondences;
//! assert_eq!(c.pixels.len(), c.points_m.len());
//! match &registration.pose {
//!     Ok(pose) => println!("{} inliers of {} matches", pose.inlier_count, c.pixels.len()),
//!     Err(why) => println!("no pose: {why}"),
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod error;
pub mod guided;
pub mod log;
pub mod overfit;
pub mod pipeline;
pub mod prefetch;
pub mod reliability;
pub mod run;
pub mod sample;
pub mod schedule;

pub use error::{Result, TrainError};
