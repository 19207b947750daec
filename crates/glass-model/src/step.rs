//! One training step of the network on one sample, as the reference's trainer does it (batch 1:
//! forward, `OverallLoss`, backward, optimiser step, gradients cleared): the gradients come from
//! [`gradients`], the update from [`crate::optim::Adam`]. `glass train`, `glass bench train` and
//! the training-parity tests run this code.

use tch::{Kind, Tensor};

use crate::error::Result;
use crate::loss::LossOutput;
use crate::model::{Matr, MatrInput, TrainingTargets};

/// The trainable variables of a model, sorted by name (the order of the gradients).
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

/// The loss terms of one sample (already weighted, as [`Matr::loss`] returns them).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossTerms {
    pub total: f64,
    pub coarse: f64,
    pub fine: f64,
    pub normal: f64,
    pub consistency: f64,
}

impl LossTerms {
    /// The values of [`Matr::loss`]'s terms (host reads).
    pub fn of(losses: &LossOutput) -> Self {
        let value = |t: &Tensor| t.double_value(&[]);
        LossTerms {
            total: value(&losses.total),
            coarse: value(&losses.coarse),
            fine: value(&losses.fine),
            normal: value(&losses.normal),
            consistency: value(&losses.consistency),
        }
    }

    /// Adds `other` term by term.
    pub fn add(&mut self, other: &LossTerms) {
        self.total += other.total;
        self.coarse += other.coarse;
        self.fine += other.fine;
        self.normal += other.normal;
        self.consistency += other.consistency;
    }

    /// Every term times `s`.
    pub fn scaled(&self, s: f64) -> LossTerms {
        LossTerms {
            total: self.total * s,
            coarse: self.coarse * s,
            fine: self.fine * s,
            normal: self.normal * s,
            consistency: self.consistency * s,
        }
    }

    /// True when no term is NaN or infinite.
    pub fn is_finite(&self) -> bool {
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

/// What one backward pass gives.
#[derive(Debug)]
pub struct Gradients {
    /// The losses of the forward.
    pub terms: LossTerms,
    /// The reference's fine "recall" of the forward.
    pub fine_recall: f64,
    /// One gradient per parameter of the `params` given, in their order; an undefined tensor
    /// where no gradient reaches the parameter. Empty when the loss has no gradient at all, or
    /// when a loss term is not finite (nothing to apply then).
    pub grads: Vec<Tensor>,
}

impl Gradients {
    /// The global L2 norm of the gradients (the fixtures' `grad_norm`, before weight decay).
    pub fn global_norm(&self) -> f64 {
        self.grads
            .iter()
            .filter(|g| g.defined())
            .map(|g| {
                let n = g.norm().to_kind(Kind::Double).double_value(&[]);
                n * n
            })
            .sum::<f64>()
            .sqrt()
    }
}

/// Forward on `input`, the losses against `targets` at (fractional) `epoch`, and the gradients
/// of `params` (see [`trainable`]).
pub fn gradients(
    model: &Matr,
    params: &[(String, Tensor)],
    input: &MatrInput,
    targets: &TrainingTargets,
    epoch: f64,
) -> Result<Gradients> {
    gradients_timed(model, params, input, targets, epoch, &mut |_| {})
}

/// [`gradients`], calling `mark(part)` after each part: the forward's stages (see
/// [`Matr::features_for_training`]), `loss` and `backward` (for `glass bench train`).
pub fn gradients_timed(
    model: &Matr,
    params: &[(String, Tensor)],
    input: &MatrInput,
    targets: &TrainingTargets,
    epoch: f64,
    mark: &mut dyn FnMut(&'static str),
) -> Result<Gradients> {
    let features = model.features_for_training(input, mark)?;
    let losses = model.loss(&features, &input.pyramid, targets, epoch)?;
    let terms = LossTerms::of(&losses);
    let fine_recall = losses.fine_recall.double_value(&[]);
    mark("loss");
    let grads = if terms.is_finite() && losses.total.requires_grad() {
        let vars: Vec<&Tensor> = params.iter().map(|(_, t)| t).collect();
        Tensor::f_run_backward(&[&losses.total], &vars, false, false)?
    } else {
        Vec::new()
    };
    mark("backward");
    Ok(Gradients {
        terms,
        fine_recall,
        grads,
    })
}
