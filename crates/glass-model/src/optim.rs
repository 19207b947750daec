//! Adam with `torch.optim.Adam`'s semantics (L2 weight decay added to the gradient, bias
//! corrections, a step count per parameter, parameters without a gradient skipped) whose state
//! (step, first and second moments per variable name) is saved to and loaded from a safetensors
//! file, so that a resumed run continues exactly (tch's optimiser cannot save its moments).
//!
//! Per parameter `p` with gradient `g`, at its step `t` (1-based), in the order of PyTorch's
//! single-tensor CPU implementation (the training-parity fixture's):
//! `g <- g + wd p`, `m <- lerp(m, g, 1 - b1)`, `v <- b2 v + (1 - b2) g^2`,
//! `p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
//! The moments and the parameter are updated in place, the gradient's storage is reused for
//! the denominator: two temporaries per tensor.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use tch::{Kind, Tensor};

use crate::checkpoint::{read_tensor_file, write_tensor_file};
use crate::error::{ModelError, Result};

/// Format tag of a train-state file.
pub const FORMAT: &str = "glass-adam/1";

/// The moments of one parameter.
#[derive(Debug)]
struct Moments {
    step: i64,
    m: Tensor,
    v: Tensor,
}

/// The optimiser and its state.
#[derive(Debug)]
pub struct Adam {
    /// Learning rate (set per epoch by the schedule).
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// L2 penalty added to the gradient (torch.optim.Adam's `weight_decay`).
    pub weight_decay: f64,
    state: BTreeMap<String, Moments>,
}

fn state_err(path: &Path, reason: impl Into<String>) -> ModelError {
    ModelError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

impl Adam {
    /// PyTorch's defaults (betas 0.9 / 0.999, eps 1e-8) with `lr` and `weight_decay`.
    pub fn new(lr: f64, weight_decay: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            state: BTreeMap::new(),
        }
    }

    /// The step count of a parameter (0 before its first update).
    pub fn step_of(&self, name: &str) -> i64 {
        self.state.get(name).map_or(0, |s| s.step)
    }

    /// One update of `params` (name, variable) with `grads` (same order; an undefined tensor =
    /// no gradient: the parameter is left alone, as PyTorch does for `grad is None`). The
    /// gradients are consumed (weight decay is added to them in place).
    pub fn step(&mut self, params: &[(String, Tensor)], grads: &[Tensor]) -> Result<()> {
        if params.len() != grads.len() {
            return Err(ModelError::Input(format!(
                "{} parameters, {} gradients",
                params.len(),
                grads.len()
            )));
        }
        tch::no_grad(|| -> Result<()> {
            for ((name, param), grad) in params.iter().zip(grads) {
                if !grad.defined() {
                    continue;
                }
                let mut param = param.shallow_clone();
                let mut g = grad.shallow_clone();
                if self.weight_decay != 0.0 {
                    let _ = g.f_add_(&(&param * self.weight_decay))?;
                }
                let s = self.state.entry(name.clone()).or_insert_with(|| Moments {
                    step: 0,
                    m: param.zeros_like(),
                    v: param.zeros_like(),
                });
                s.step += 1;
                let t = s.step as f64;
                let _ = s.m.f_lerp_(&g, 1.0 - self.beta1)?;
                let _ = s.v.f_mul_scalar_(self.beta2)?;
                let _ = g.f_mul_(&g.shallow_clone())?; // g^2, in place: g is not read again
                let _ = s.v.f_add_(&g.f_mul_scalar_(1.0 - self.beta2)?)?;
                let bias1 = 1.0 - self.beta1.powf(t);
                let bias2_sqrt = (1.0 - self.beta2.powf(t)).sqrt();
                // denom reuses g's storage: sqrt(v) / sqrt(bias2) + eps.
                let mut denom = g;
                denom.f_copy_(&s.v)?;
                let _ = denom.f_sqrt_()?;
                let _ = denom.f_div_scalar_(bias2_sqrt)?;
                let _ = denom.f_add_scalar_(self.eps)?;
                let mut update = s.m.f_div(&denom)?;
                let _ = update.f_mul_scalar_(self.lr / bias1)?;
                let _ = param.f_sub_(&update)?;
            }
            Ok(())
        })
    }

    /// Writes the state (moments and steps per name, hyper-parameters and `metadata`) to
    /// `path` as safetensors (the caller makes it atomic).
    pub fn save(&self, path: &Path, metadata: &BTreeMap<String, String>) -> Result<()> {
        let mut tensors = BTreeMap::new();
        for (name, s) in &self.state {
            tensors.insert(format!("m.{name}"), s.m.shallow_clone());
            tensors.insert(format!("v.{name}"), s.v.shallow_clone());
            tensors.insert(format!("step.{name}"), Tensor::from_slice(&[s.step]));
        }
        let mut meta: HashMap<String, String> = metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        meta.insert("glass.format".into(), FORMAT.into());
        // `{:?}` of an f64 round-trips exactly.
        for (key, value) in [
            ("adam.lr", self.lr),
            ("adam.beta1", self.beta1),
            ("adam.beta2", self.beta2),
            ("adam.eps", self.eps),
            ("adam.weight_decay", self.weight_decay),
        ] {
            meta.insert(key.into(), format!("{value:?}"));
        }
        write_tensor_file(path, &tensors, meta)
    }

    /// Reads a state written by [`Adam::save`]; returns it with the file's metadata. Moments
    /// are moved to `device`.
    pub fn load(path: &Path, device: tch::Device) -> Result<(Self, HashMap<String, String>)> {
        let file = read_tensor_file(path)?;
        let meta = file.metadata;
        if meta.get("glass.format").map(String::as_str) != Some(FORMAT) {
            return Err(state_err(
                path,
                format!("not a glass optimiser state ({FORMAT})"),
            ));
        }
        let num = |key: &str| -> Result<f64> {
            let text = meta
                .get(key)
                .ok_or_else(|| state_err(path, format!("no {key} in the metadata")))?;
            text.parse::<f64>()
                .map_err(|e| state_err(path, format!("{key} = {text}: {e}")))
        };
        let mut adam = Self {
            lr: num("adam.lr")?,
            beta1: num("adam.beta1")?,
            beta2: num("adam.beta2")?,
            eps: num("adam.eps")?,
            weight_decay: num("adam.weight_decay")?,
            state: BTreeMap::new(),
        };
        let mut tensors = file.tensors;
        let names: Vec<String> = tensors
            .keys()
            .filter_map(|k| k.strip_prefix("step.").map(str::to_string))
            .collect();
        for name in names {
            let mut take = |prefix: &str| {
                tensors
                    .remove(&format!("{prefix}.{name}"))
                    .ok_or_else(|| state_err(path, format!("no {prefix}.{name}")))
            };
            let step = take("step")?;
            let m = take("m")?;
            let v = take("v")?;
            if step.kind() != Kind::Int64 || m.size() != v.size() {
                return Err(state_err(path, format!("malformed state of {name}")));
            }
            adam.state.insert(
                name,
                Moments {
                    step: step.int64_value(&[0]),
                    m: m.to_device(device),
                    v: v.to_device(device),
                },
            );
        }
        if let Some(extra) = tensors.keys().next() {
            return Err(state_err(path, format!("unexpected tensor {extra}")));
        }
        Ok((adam, meta))
    }

    /// Checks that every stored moment belongs to one of `params` with its shape.
    pub fn check_against(&self, params: &[(String, Tensor)]) -> Result<()> {
        for (name, s) in &self.state {
            let Some((_, p)) = params.iter().find(|(n, _)| n == name) else {
                return Err(ModelError::Input(format!(
                    "optimiser state of {name}, which is not a trainable weight of this model"
                )));
            };
            if p.size() != s.m.size() {
                return Err(ModelError::Input(format!(
                    "optimiser state of {name} has shape {:?}, the weight {:?}",
                    s.m.size(),
                    p.size()
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use tch::Device;

    /// f(x) = sum x^2 / 2 at x0 = (1, -2): grad = x (+ wd x).
    fn two_steps(adam: &mut Adam) -> Vec<f64> {
        let x = Tensor::from_slice(&[1.0f32, -2.0]).set_requires_grad(true);
        let params = vec![("x".to_string(), x.shallow_clone())];
        for _ in 0..2 {
            let loss = (&x * &x).sum(Kind::Float) / 2.0;
            let grads = Tensor::run_backward(&[loss], &[&x], false, false);
            adam.step(&params, &grads).unwrap();
        }
        Vec::<f64>::try_from(x.to_kind(Kind::Double)).unwrap()
    }

    /// Adam by hand in f64.
    fn reference(x0: [f64; 2], lr: f64, wd: f64, steps: usize) -> [f64; 2] {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
        let mut out = x0;
        for x in out.iter_mut() {
            let (mut m, mut v) = (0.0, 0.0);
            for t in 1..=steps {
                let g = *x + wd * *x;
                m = b1 * m + (1.0 - b1) * g;
                v = b2 * v + (1.0 - b2) * g * g;
                let mhat = m / (1.0 - b1.powi(t as i32));
                let vhat = v / (1.0 - b2.powi(t as i32));
                *x -= lr * mhat / (vhat.sqrt() + eps);
            }
        }
        out
    }

    #[test]
    fn train_adam_two_steps_match_hand_computed_values() {
        // Step 1 moves every coordinate by lr against its sign (m_hat / sqrt(v_hat) = 1).
        let mut adam = Adam::new(0.1, 0.0);
        let x = two_steps(&mut adam);
        let want = reference([1.0, -2.0], 0.1, 0.0, 2);
        for (a, b) in x.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{x:?} vs {want:?}");
        }
        // By hand: step 1 gives (0.9, -1.9); step 2 (g = x, m = 0.18, v = 0.001809 for the
        // first coordinate) gives 0.9 - 0.1 * (0.18 / 0.19) / sqrt(0.001809 / 0.001999).
        assert!((x[0] - 0.800_412_23).abs() < 1e-6, "{x:?}");
        assert!((x[1] + 1.800_166_49).abs() < 1e-6, "{x:?}");
        assert_eq!(adam.step_of("x"), 2);

        let mut decayed = Adam::new(0.1, 0.5);
        let x = two_steps(&mut decayed);
        let want = reference([1.0, -2.0], 0.1, 0.5, 2);
        for (a, b) in x.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{x:?} vs {want:?}");
        }
    }

    #[test]
    fn train_adam_skips_parameters_without_gradient() {
        let mut adam = Adam::new(0.1, 0.1);
        let p = Tensor::from_slice(&[3.0f32]);
        let params = vec![("p".to_string(), p.shallow_clone())];
        adam.step(&params, &[Tensor::new()]).unwrap();
        assert_eq!(p.double_value(&[0]), 3.0);
        assert_eq!(adam.step_of("p"), 0);
    }

    #[test]
    fn train_adam_state_round_trips() {
        let mut adam = Adam::new(0.01, 1e-6);
        two_steps(&mut adam);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.safetensors");
        let meta = BTreeMap::from([("epoch".to_string(), "3".to_string())]);
        adam.save(&path, &meta).unwrap();
        let (back, m) = Adam::load(&path, Device::Cpu).unwrap();
        assert_eq!(m.get("epoch").map(String::as_str), Some("3"));
        assert_eq!(back.lr, 0.01);
        assert_eq!(back.weight_decay, 1e-6);
        assert_eq!(back.step_of("x"), 2);
        assert!(back.state["x"].m.equal(&adam.state["x"].m));
        assert!(back.state["x"].v.equal(&adam.state["x"].v));
        // The next steps of both agree bit for bit.
        let (mut a, mut b) = (adam, back);
        assert_eq!(two_steps(&mut a), two_steps(&mut b));
    }
}
