//! Training of the network on a prepared 2D3D-MATR benchmark (`glass train`): the per-epoch
//! pair order, one optimisation step, the validation loss, the log rows and the loss plot. The
//! command itself (files of the run folder, resume) is `crate::train_cmd`.

pub mod adam;
pub mod sample;

use std::path::Path;

use anyhow::{bail, Result};
use glass_data::matr::{MatrBenchmark, MatrPair};
use glass_model::config::MatrConfig;
use glass_model::Matr;
use image::{Rgb, RgbImage};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Tensor};

use self::adam::Adam;
use self::sample::{build_sample, sub_seed, SampleOptions};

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

/// The loss terms of one sample (already weighted, as `Matr::loss` returns them).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossTerms {
    pub total: f64,
    pub coarse: f64,
    pub fine: f64,
    pub normal: f64,
    pub consistency: f64,
}

impl LossTerms {
    fn add(&mut self, other: &LossTerms) {
        self.total += other.total;
        self.coarse += other.coarse;
        self.fine += other.fine;
        self.normal += other.normal;
        self.consistency += other.consistency;
    }

    fn scaled(&self, s: f64) -> LossTerms {
        LossTerms {
            total: self.total * s,
            coarse: self.coarse * s,
            fine: self.fine * s,
            normal: self.normal * s,
            consistency: self.consistency * s,
        }
    }

    fn is_finite(&self) -> bool {
        [
            self.total,
            self.coarse,
            self.fine,
            self.normal,
            self.consistency,
        ]
        .iter()
        .all(|x| x.is_finite())
    }
}

/// The trainable variables of a model, sorted by name.
pub fn trainable(model: &Matr) -> Vec<(String, Tensor)> {
    let mut vars: Vec<(String, Tensor)> = model
        .var_store()
        .variables()
        .into_iter()
        .filter(|(_, t)| t.requires_grad())
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

/// What one pass needs besides the model.
pub struct Context<'a> {
    pub bench: &'a MatrBenchmark,
    pub config: &'a MatrConfig,
    pub sample: &'a SampleOptions,
    pub device: Device,
}

/// Which pair failed how: a non-finite loss stops training.
fn non_finite(what: &str, epoch: usize, pair: &MatrPair, t: &LossTerms) -> anyhow::Error {
    anyhow::anyhow!(
        "{what} loss is not finite in epoch {} at pair {} / {}: total {}, coarse {}, fine {}, \
         normal {}, consistency {} (the checkpoint of the last finished epoch is kept)",
        epoch + 1,
        pair.image_file,
        pair.cloud_file,
        t.total,
        t.coarse,
        t.fine,
        t.normal,
        t.consistency
    )
}

/// One optimisation step on `pair` at fractional epoch `epoch_f`; returns its losses and the
/// seconds spent building the sample. Errors (without touching the weights) when a loss is not
/// finite.
#[allow(clippy::too_many_arguments)]
pub fn train_step(
    model: &Matr,
    params: &[(String, Tensor)],
    adam: &mut Adam,
    cx: &Context<'_>,
    pair: &MatrPair,
    seed: u64,
    epoch: usize,
    epoch_f: f64,
) -> Result<(LossTerms, f64)> {
    let start = std::time::Instant::now();
    let crate::train::sample::Sample { input, targets, .. } =
        build_sample(cx.bench, pair, cx.config, cx.sample, seed, cx.device)?;
    let sample_secs = start.elapsed().as_secs_f64();
    let features = model.features(&input)?;
    let losses = model.loss(&features, &input.pyramid, &targets, epoch_f)?;
    let terms = LossTerms {
        total: losses.total.double_value(&[]),
        coarse: losses.coarse.double_value(&[]),
        fine: losses.fine.double_value(&[]),
        normal: losses.normal.double_value(&[]),
        consistency: losses.consistency.double_value(&[]),
    };
    if !terms.is_finite() {
        return Err(non_finite("training", epoch, pair, &terms));
    }
    if losses.total.requires_grad() {
        let vars: Vec<&Tensor> = params.iter().map(|(_, t)| t).collect();
        let grads = Tensor::f_run_backward(&[&losses.total], &vars, false, false)?;
        adam.step(params, &grads)?;
    }
    Ok((terms, sample_secs))
}

/// The mean losses over `pairs` without gradients (fixed sample seeds, no augmentation).
pub fn validate(
    model: &Matr,
    cx: &Context<'_>,
    pairs: &[MatrPair],
    seed: u64,
    epoch: usize,
) -> Result<Option<LossTerms>> {
    if pairs.is_empty() {
        return Ok(None);
    }
    let opts = SampleOptions {
        augment: false,
        ..cx.sample.clone()
    };
    let mut sum = LossTerms::default();
    for (i, pair) in pairs.iter().enumerate() {
        let crate::train::sample::Sample { input, targets, .. } = build_sample(
            cx.bench,
            pair,
            cx.config,
            &opts,
            val_sample_seed(seed, i),
            cx.device,
        )?;
        let terms = tch::no_grad(|| -> Result<LossTerms> {
            let features = model.features(&input)?;
            let l = model.loss(&features, &input.pyramid, &targets, (epoch + 1) as f64)?;
            Ok(LossTerms {
                total: l.total.double_value(&[]),
                coarse: l.coarse.double_value(&[]),
                fine: l.fine.double_value(&[]),
                normal: l.normal.double_value(&[]),
                consistency: l.consistency.double_value(&[]),
            })
        })?;
        if !terms.is_finite() {
            return Err(non_finite("validation", epoch, pair, &terms));
        }
        sum.add(&terms);
    }
    Ok(Some(sum.scaled(1.0 / pairs.len() as f64)))
}

/// Sums of the loss terms over an epoch.
#[derive(Debug, Default)]
pub struct EpochSums {
    sum: LossTerms,
    count: usize,
}

impl EpochSums {
    pub fn push(&mut self, t: &LossTerms) {
        self.sum.add(t);
        self.count += 1;
    }

    pub fn mean(&self) -> LossTerms {
        if self.count == 0 {
            LossTerms::default()
        } else {
            self.sum.scaled(1.0 / self.count as f64)
        }
    }
}

/// One row of `log.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRow {
    /// 1-based epoch.
    pub epoch: usize,
    /// Optimisation steps so far (all epochs).
    pub step: u64,
    pub lr: f64,
    /// Mean training losses of the epoch.
    pub train: LossTerms,
    /// Mean validation loss (total), `None` when the split is empty.
    pub val: Option<f64>,
    /// Wall-clock seconds of the epoch (training and validation).
    pub seconds: f64,
}

/// The header of `log.csv`.
pub const LOG_HEADER: &str = "epoch,step,lr,loss,coarse,fine,normal,consistency,val_loss,seconds";

impl LogRow {
    /// The CSV line (no newline). Floats are written with Rust's shortest round-trip form, so
    /// equal text means equal bits.
    pub fn to_csv(&self) -> String {
        let t = &self.train;
        format!(
            "{},{},{:?},{:?},{:?},{:?},{:?},{:?},{},{:.3}",
            self.epoch,
            self.step,
            self.lr,
            t.total,
            t.coarse,
            t.fine,
            t.normal,
            t.consistency,
            self.val.map(|v| format!("{v:?}")).unwrap_or_default(),
            self.seconds
        )
    }

    /// Parses a line of [`LogRow::to_csv`].
    pub fn parse(line: &str) -> Result<LogRow> {
        let f: Vec<&str> = line.trim().split(',').collect();
        if f.len() != 10 {
            bail!("log row '{line}' has {} fields, expected 10", f.len());
        }
        let num = |i: usize| -> Result<f64> { Ok(f[i].parse::<f64>()?) };
        Ok(LogRow {
            epoch: f[0].parse()?,
            step: f[1].parse()?,
            lr: num(2)?,
            train: LossTerms {
                total: num(3)?,
                coarse: num(4)?,
                fine: num(5)?,
                normal: num(6)?,
                consistency: num(7)?,
            },
            val: if f[8].is_empty() { None } else { Some(num(8)?) },
            seconds: num(9)?,
        })
    }
}

/// Reads the rows of a `log.csv` (missing file: none).
pub fn read_log(path: &Path) -> Result<Vec<LogRow>> {
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path)?;
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(LogRow::parse)
        .collect()
}

/// The loss curves (one polyline per term, log scale would hide zeros: linear, each term over
/// the common range) as a 640x400 picture; `None` with fewer than two rows.
pub fn plot_losses(rows: &[LogRow]) -> Option<RgbImage> {
    if rows.len() < 2 {
        return None;
    }
    let (w, h, margin) = (640u32, 400u32, 30u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    type Series = (Rgb<u8>, Vec<f64>);
    let series: Vec<Series> = vec![
        (Rgb([0, 0, 0]), rows.iter().map(|r| r.train.total).collect()),
        (
            Rgb([31, 119, 180]),
            rows.iter().map(|r| r.train.coarse).collect(),
        ),
        (
            Rgb([44, 160, 44]),
            rows.iter().map(|r| r.train.fine).collect(),
        ),
        (
            Rgb([148, 103, 189]),
            rows.iter().map(|r| r.train.normal).collect(),
        ),
        (
            Rgb([140, 86, 75]),
            rows.iter().map(|r| r.train.consistency).collect(),
        ),
        (
            Rgb([214, 39, 40]),
            rows.iter().map(|r| r.val.unwrap_or(f64::NAN)).collect(),
        ),
    ];
    let finite = series
        .iter()
        .flat_map(|(_, v)| v.iter())
        .filter(|x| x.is_finite());
    let max = finite.clone().fold(f64::MIN, |a, &b| a.max(b));
    let min = finite.fold(f64::MAX, |a, &b| a.min(b)).min(0.0);
    let span = if max > min { max - min } else { 1.0 };
    let to_xy = |i: usize, y: f64| -> (f64, f64) {
        let x = f64::from(margin) + i as f64 * f64::from(w - 2 * margin) / (rows.len() - 1) as f64;
        let y = f64::from(h - margin) - (y - min) / span * f64::from(h - 2 * margin);
        (x, y)
    };
    // Axes.
    for x in margin..w - margin {
        img.put_pixel(x, h - margin, Rgb([128, 128, 128]));
    }
    for y in margin..=h - margin {
        img.put_pixel(margin, y, Rgb([128, 128, 128]));
    }
    for (colour, values) in &series {
        for i in 1..values.len() {
            let (a, b) = (values[i - 1], values[i]);
            if !(a.is_finite() && b.is_finite()) {
                continue;
            }
            let (x0, y0) = to_xy(i - 1, a);
            let (x1, y1) = to_xy(i, b);
            let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
            for s in 0..=n {
                let f = s as f64 / n as f64;
                let (x, y) = (x0 + f * (x1 - x0), y0 + f * (y1 - y0));
                for (dx, dy) in [(0i64, 0i64), (1, 0), (0, 1)] {
                    let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                    if (0..i64::from(w)).contains(&px) && (0..i64::from(h)).contains(&py) {
                        img.put_pixel(px as u32, py as u32, *colour);
                    }
                }
            }
        }
    }
    Some(img)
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
    fn train_log_rows_round_trip_exactly() {
        let row = LogRow {
            epoch: 3,
            step: 12,
            lr: 1e-4 * 0.95f64.powi(2),
            train: LossTerms {
                total: 0.1 + 0.2,
                coarse: 1.0 / 3.0,
                fine: 2.5,
                normal: 0.0,
                consistency: 1e-9,
            },
            val: Some(std::f64::consts::PI),
            seconds: 1.25,
        };
        assert_eq!(LogRow::parse(&row.to_csv()).unwrap(), row);
        let no_val = LogRow { val: None, ..row };
        assert_eq!(LogRow::parse(&no_val.to_csv()).unwrap(), no_val);
        assert_eq!(LOG_HEADER.split(',').count(), 10);
    }

    #[test]
    fn train_lr_follows_the_step_schedule() {
        assert_eq!(epoch_lr(1e-4, 0.95, 0), 1e-4);
        assert!((epoch_lr(1e-4, 0.95, 2) - 1e-4 * 0.9025).abs() < 1e-18);
    }

    #[test]
    fn train_loss_plot_draws_the_curves() {
        let rows: Vec<LogRow> = (0..3)
            .map(|i| LogRow {
                epoch: i + 1,
                step: i as u64,
                lr: 1e-4,
                train: LossTerms {
                    total: 3.0 - i as f64,
                    ..LossTerms::default()
                },
                val: None,
                seconds: 1.0,
            })
            .collect();
        assert!(plot_losses(&rows[..1]).is_none());
        let img = plot_losses(&rows).unwrap();
        let black = img.pixels().filter(|p| **p == Rgb([0, 0, 0])).count();
        assert!(black > 100, "{black} pixels of the total-loss curve");
    }
}
