//! Adam with `torch.optim.Adam`'s semantics (L2 weight decay added to the gradient, bias
//! corrections, a step count per parameter, parameters without a gradient skipped) whose state
//! (step, first and second moments per variable name) is saved to and loaded from a safetensors
//! file, so that a resumed run continues exactly (tch's optimiser cannot save its moments).
//!
//! Per parameter `p` with gradient `g`, at its step `t` (1-based):
//! `g <- g + wd p`, `m <- m + (1 - b1)(g - m)`, `v <- b2 v + (1 - b2) g^2`,
//! `p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use glass_model::checkpoint::{read_tensor_file, write_tensor_file};
use tch::{Kind, Tensor};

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
    #[cfg(test)]
    pub fn step_of(&self, name: &str) -> i64 {
        self.state.get(name).map_or(0, |s| s.step)
    }

    /// One update of `params` (name, variable) with `grads` (same order; an undefined tensor =
    /// no gradient: the parameter is left alone, as PyTorch does for `grad is None`).
    pub fn step(&mut self, params: &[(String, Tensor)], grads: &[Tensor]) -> Result<()> {
        if params.len() != grads.len() {
            bail!("{} parameters, {} gradients", params.len(), grads.len());
        }
        tch::no_grad(|| -> Result<()> {
            for ((name, param), grad) in params.iter().zip(grads) {
                if !grad.defined() {
                    continue;
                }
                let mut param = param.shallow_clone();
                let g = if self.weight_decay != 0.0 {
                    grad + &param * self.weight_decay
                } else {
                    grad.shallow_clone()
                };
                let s = self.state.entry(name.clone()).or_insert_with(|| Moments {
                    step: 0,
                    m: param.zeros_like(),
                    v: param.zeros_like(),
                });
                s.step += 1;
                let t = s.step as f64;
                s.m = &s.m + (&g - &s.m) * (1.0 - self.beta1);
                s.v = &s.v * self.beta2 + &g * &g * (1.0 - self.beta2);
                let bias1 = 1.0 - self.beta1.powf(t);
                let bias2 = 1.0 - self.beta2.powf(t);
                let denom = s.v.sqrt() / bias2.sqrt() + self.eps;
                let update = &s.m / denom * (self.lr / bias1);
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
            .with_context(|| format!("writing the optimiser state {}", path.display()))
    }

    /// Reads a state written by [`Adam::save`]; returns it with the file's metadata. Moments
    /// are moved to `device`.
    pub fn load(path: &Path, device: tch::Device) -> Result<(Self, HashMap<String, String>)> {
        let file = read_tensor_file(path)?;
        let meta = file.metadata;
        if meta.get("glass.format").map(String::as_str) != Some(FORMAT) {
            bail!("{}: not a glass optimiser state ({FORMAT})", path.display());
        }
        let num = |key: &str| -> Result<f64> {
            meta.get(key)
                .ok_or_else(|| anyhow!("{}: no {key} in the metadata", path.display()))?
                .parse::<f64>()
                .with_context(|| format!("{}: {key}", path.display()))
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
                    .ok_or_else(|| anyhow!("{}: no {prefix}.{name}", path.display()))
            };
            let step = take("step")?;
            let m = take("m")?;
            let v = take("v")?;
            if step.kind() != Kind::Int64 || m.size() != v.size() {
                bail!("{}: malformed state of {name}", path.display());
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
            bail!("{}: unexpected tensor {extra}", path.display());
        }
        Ok((adam, meta))
    }

    /// Checks that every stored moment belongs to one of `params` with its shape.
    pub fn check_against(&self, params: &[(String, Tensor)]) -> Result<()> {
        for (name, s) in &self.state {
            let Some((_, p)) = params.iter().find(|(n, _)| n == name) else {
                bail!("optimiser state of {name}, which is not a trainable weight of this model");
            };
            if p.size() != s.m.size() {
                bail!(
                    "optimiser state of {name} has shape {:?}, the weight {:?}",
                    s.m.size(),
                    p.size()
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
