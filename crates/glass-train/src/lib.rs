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
