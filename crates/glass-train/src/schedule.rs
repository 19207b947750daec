//! The order of training: which pair comes when (a shuffle per epoch), every sample's seed,
//! the learning rate of an epoch. All of it depends on (seed, epoch, pair index) only, so a
//! resumed run sees what an uninterrupted one sees.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use crate::sample::sub_seed;

/// Salt of the per-epoch order.
const SALT_ORDER: u64 = 0x006f_7264_6572;
/// Salt of the per-epoch sample seeds.
const SALT_TRAIN: u64 = 0x0074_7261_696e;
/// Salt of the validation sample seeds (the same every epoch).
const SALT_VAL: u64 = 0x0076_616c;

/// The train pairs of epoch `epoch` (0-based) in their order: a shuffle of `0..n` that depends
/// on `(seed, epoch)` only, so that a resumed run sees the same order.
pub fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(sub_seed(seed, SALT_ORDER), epoch as u64));
    order.shuffle(&mut rng);
    order
}

/// The seed of the sample of train pair `pair_index` (index in the split) in epoch `epoch`.
pub fn train_sample_seed(seed: u64, epoch: usize, pair_index: usize) -> u64 {
    sub_seed(
        sub_seed(sub_seed(seed, SALT_TRAIN), epoch as u64),
        pair_index as u64,
    )
}

/// The seed of the sample of validation pair `pair_index` (every epoch the same).
pub fn val_sample_seed(seed: u64, pair_index: usize) -> u64 {
    sub_seed(sub_seed(seed, SALT_VAL), pair_index as u64)
}

/// The learning rate of epoch `epoch` (0-based): StepLR with step 1 epoch.
pub fn epoch_lr(base: f64, decay: f64, epoch: usize) -> f64 {
    base * decay.powi(epoch as i32)
}

/// At most `max` of `items`, evenly spaced over them (the first included), in their order.
pub fn evenly_spaced<T>(items: Vec<T>, max: usize) -> Vec<T> {
    let n = items.len();
    if n <= max {
        return items;
    }
    let keep: std::collections::BTreeSet<usize> = (0..max).map(|i| i * n / max).collect();
    items
        .into_iter()
        .enumerate()
        .filter_map(|(i, item)| keep.contains(&i).then_some(item))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_epoch_order_depends_on_seed_and_epoch_only() {
        let a = epoch_order(20, 5, 0);
        assert_eq!(a, epoch_order(20, 5, 0));
        assert_ne!(a, epoch_order(20, 5, 1));
        assert_ne!(a, epoch_order(20, 6, 0));
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..20).collect::<Vec<_>>());
    }

    #[test]
    fn train_lr_follows_the_step_schedule() {
        assert_eq!(epoch_lr(1e-4, 0.95, 0), 1e-4);
        assert!((epoch_lr(1e-4, 0.95, 2) - 1e-4 * 0.9025).abs() < 1e-18);
    }

    #[test]
    fn evenly_spaced_keeps_all_or_spreads_the_choice() {
        assert_eq!(evenly_spaced(vec![1, 2, 3], 5), vec![1, 2, 3]);
        assert_eq!(evenly_spaced((0..10).collect(), 3), vec![0, 3, 6]);
        assert_eq!(evenly_spaced((0..10).collect(), 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(evenly_spaced((0..7).collect(), 1), vec![0]);
    }
}
