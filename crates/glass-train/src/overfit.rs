//! The one-pair learning curve of the training-parity fixture (`glass train --overfit-fixture`):
//! from the matr-small weights, the matr-small pair is fitted for N Adam updates at a fixed
//! learning rate, exactly as `shared/data/reference/matr-small-train` made its
//! `overfit_lr*.csv` with the public 2D3D-MATR code (batch 1, no augmentation, the fixture's
//! fine-loss rows, weight decay 1e-6), and every 25 updates (and at the last) the reference's
//! evaluation forward is scored ([`glass_model::reference::ReferencePair::evaluate`]). The rows
//! have the fixture CSVs' columns, so the two curves can be put side by side.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glass_model::loss::sample_pair_rows;
use glass_model::optim::Adam;
use glass_model::reference::{load_matr_small_model, read_npy, OnePairEval, ReferencePair};
use glass_model::step::{gradients, trainable};
use tch::{Device, Tensor};

use crate::error::{bad, Result};

/// The columns of the fixture's `overfit_lr*.csv`.
pub const OVERFIT_HEADER: &str = "step,c_loss,f_loss,loss,f_recall,grad_norm,eval_num_coarse,\
                                  eval_PIR_overlap_gt0,eval_PIR_code_overlap_gt0p3,\
                                  eval_num_fine,eval_fine_IR_5cm,sec_train,sec_eval";

/// How the pair is fitted.
#[derive(Debug, Clone)]
pub struct OverfitOptions {
    /// The matr-small-train folder (the matr-small folder beside it holds the weights and the
    /// pair).
    pub fixture: PathBuf,
    /// Adam updates.
    pub steps: usize,
    /// The fixed learning rate (the fixture has 1e-3 and 1e-4).
    pub lr: f64,
    /// Evaluate every this many updates (and after the last).
    pub eval_every: usize,
    pub device: Device,
}

/// One row: the losses at the weights after `step` updates, and the evaluation at those weights
/// on the rows that have one.
#[derive(Debug, Clone)]
pub struct OverfitRow {
    pub step: usize,
    pub c_loss: f64,
    pub f_loss: f64,
    pub loss: f64,
    pub f_recall: f64,
    /// Global L2 norm of the gradient (before weight decay; the last row's is not applied).
    pub grad_norm: f64,
    pub eval: Option<OnePairEval>,
    /// Seconds of the forward, backward and update.
    pub sec_train: f64,
    /// Seconds of the evaluation forward.
    pub sec_eval: Option<f64>,
}

impl OverfitRow {
    /// The CSV line of [`OVERFIT_HEADER`].
    pub fn to_csv(&self) -> String {
        let e = |f: fn(&OnePairEval) -> String| self.eval.as_ref().map(f).unwrap_or_default();
        format!(
            "{},{:.9},{:.9},{:.9},{:.9},{:.9},{},{},{},{},{},{:.4},{}",
            self.step,
            self.c_loss,
            self.f_loss,
            self.loss,
            self.f_recall,
            self.grad_norm,
            e(|e| e.num_coarse.to_string()),
            e(|e| format!("{:.10}", e.pir_overlap_gt0)),
            e(|e| format!("{:.10}", e.pir_code)),
            e(|e| e.num_fine.to_string()),
            e(|e| format!("{:.10}", e.fine_ir)),
            self.sec_train,
            self.sec_eval.map(|s| format!("{s:.4}")).unwrap_or_default()
        )
    }
}

/// The matr-small folder of a matr-small-train fixture.
fn matr_small_of(fixture: &Path) -> Result<PathBuf> {
    let small = fixture.join("..").join("matr-small");
    let need = [
        fixture.join("overfit_fine_sel_indices.npy"),
        small.join("model_state_dict.safetensors"),
    ];
    if let Some(missing) = need.iter().find(|p| !p.is_file()) {
        return Err(bad(format!(
            "--overfit-fixture {}: {} is missing (expected the matr-small-train folder with \
             matr-small beside it, as in shared/data/reference)",
            fixture.display(),
            missing.display()
        )));
    }
    Ok(small)
}

/// Fits the fixture's pair; `on_row` hears of every row as it is made.
pub fn overfit(o: &OverfitOptions, mut on_row: impl FnMut(&OverfitRow)) -> Result<Vec<OverfitRow>> {
    if o.steps == 0 || o.eval_every == 0 {
        return Err(bad("--steps and the evaluation interval must be >= 1"));
    }
    if !(o.lr > 0.0 && o.lr.is_finite()) {
        return Err(bad(format!("--lr {}: must be finite and > 0", o.lr)));
    }
    let small = matr_small_of(&o.fixture)?;
    let model = load_matr_small_model(&small, o.device)?;
    let pair = ReferencePair::load(&small, o.device)?;
    // Row t of the fixture's draws is the reference's np.random.seed(t) sample; beyond them
    // (a longer run than the fixture's) rows are drawn with our seeded sampler.
    let draws = read_npy(&o.fixture, "overfit_fine_sel_indices", o.device)?;
    let fixture_rows = draws.size()[0] as usize;
    let fine_rows = |t: usize| -> Tensor {
        if t < fixture_rows {
            draws.get(t as i64)
        } else {
            let max = model.config().loss.fine.max_correspondences;
            sample_pair_rows(pair.num_gt_pairs() as usize, max, t as u64, o.device)
        }
    };
    let params = trainable(&model);
    // The reference's optimiser: torch.optim.Adam, weight decay 1e-6, default betas and eps.
    let mut adam = Adam::new(o.lr, 1e-6);
    let mut rows = Vec::with_capacity(o.steps + 1);
    for t in 0..=o.steps {
        let start = Instant::now();
        let targets = pair.targets(&fine_rows(t))?;
        let last = t == o.steps;
        let g = gradients(&model, &params, &pair.input, &targets, 0.0)?;
        if !g.terms.is_finite() {
            return Err(crate::error::TrainError::Failed(format!(
                "the loss is not finite at update {t}: {:?}",
                g.terms
            )));
        }
        let grad_norm = g.global_norm();
        let mut sec_train = start.elapsed().as_secs_f64();
        // The evaluation sees the weights the losses were computed with (after t updates).
        let (eval, sec_eval) = if t % o.eval_every == 0 || last {
            let eval_start = Instant::now();
            let e = pair.evaluate(&model)?;
            (Some(e), Some(eval_start.elapsed().as_secs_f64()))
        } else {
            (None, None)
        };
        if !last && !g.grads.is_empty() {
            let update_start = Instant::now();
            adam.step(&params, &g.grads)?;
            sec_train += update_start.elapsed().as_secs_f64();
        }
        rows.push(OverfitRow {
            step: t,
            c_loss: g.terms.coarse,
            f_loss: g.terms.fine,
            loss: g.terms.total,
            f_recall: g.fine_recall,
            grad_norm,
            eval,
            sec_train,
            sec_eval,
        });
        on_row(rows.last().expect("just pushed"));
    }
    Ok(rows)
}
