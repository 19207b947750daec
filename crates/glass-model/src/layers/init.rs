//! Weight initialisation: PyTorch's default distributions (tch's own defaults use a ReLU gain
//! instead), drawn from a seeded ChaCha8 generator owned by the building thread, so that a model
//! built with a given seed is the same whatever other threads draw from torch's global generator.

use std::cell::RefCell;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::nn::Path;
use tch::Tensor;

thread_local! {
    static RNG: RefCell<ChaCha8Rng> = RefCell::new(ChaCha8Rng::seed_from_u64(0));
}

/// Seeds this thread's initialisation generator (done by [`crate::Matr::new`]).
pub fn seed(seed: u64) {
    RNG.with(|r| *r.borrow_mut() = ChaCha8Rng::seed_from_u64(seed));
}

/// `n` draws from U(lo, hi).
pub fn uniform(n: usize, lo: f64, hi: f64) -> Vec<f32> {
    RNG.with(|r| {
        let mut r = r.borrow_mut();
        (0..n).map(|_| r.random_range(lo..hi) as f32).collect()
    })
}

/// `n` draws from N(0, 1) (Box-Muller).
pub fn standard_normal(n: usize) -> Vec<f32> {
    RNG.with(|r| {
        let mut r = r.borrow_mut();
        (0..n)
            .map(|_| {
                let u1: f64 = 1.0 - r.random::<f64>(); // (0, 1]
                let u2: f64 = r.random();
                ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
            })
            .collect()
    })
}

/// A trainable variable drawn from `kaiming_uniform_(a = sqrt(5))` = U(-1/sqrt(fan_in),
/// 1/sqrt(fan_in)): the default of `nn.Linear`, `nn.Conv2d` and KPConv weights, and of their
/// biases.
pub fn fan_in_uniform(p: &Path, name: &str, dims: &[i64], fan_in: i64) -> Tensor {
    let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
    let n = dims.iter().product::<i64>() as usize;
    let values = Tensor::from_slice(&uniform(n, -bound, bound)).view(dims);
    p.var_copy(name, &values)
}
