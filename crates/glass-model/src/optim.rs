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
//! the denominator and the update: one temporary per tensor.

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
    /// The names and flat moment buffers of [`Adam::flat_step`], whose views the moments of
    /// those names are.
    flat: Option<(Vec<String>, Tensor, Tensor)>,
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
            flat: None,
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
        let (flat, rest) = self.partition(params, grads);
        if flat.len() > 1 {
            let (p, g): (Vec<_>, Vec<_>) = flat.into_iter().unzip();
            self.flat_step(&p, &g)?;
        } else {
            self.step_each(flat)?;
        }
        self.step_each(rest)
    }

    /// Splits the parameters with a gradient into the largest set that [`Adam::flat_step`]
    /// can update together (float32 on the first one's device, at its step count; in training
    /// all but the modules whose loss starts later) and the rest.
    #[allow(clippy::type_complexity)]
    fn partition(
        &self,
        params: &[(String, Tensor)],
        grads: &[Tensor],
    ) -> (
        Vec<((String, Tensor), Tensor)>,
        Vec<((String, Tensor), Tensor)>,
    ) {
        let with_grad: Vec<_> = params
            .iter()
            .zip(grads)
            .filter(|(_, g)| g.defined())
            .map(|((n, p), g)| ((n.clone(), p.shallow_clone()), g.shallow_clone()))
            .collect();
        let Some(((_, p0), _)) = with_grad.first() else {
            return (Vec::new(), Vec::new());
        };
        let device = p0.device();
        // The most common step count among the parameters with a gradient.
        let mut counts: BTreeMap<i64, usize> = BTreeMap::new();
        for ((n, _), _) in &with_grad {
            *counts.entry(self.step_of(n)).or_default() += 1;
        }
        let step = counts
            .iter()
            .max_by_key(|(_, c)| **c)
            .map_or(0, |(s, _)| *s);
        with_grad.into_iter().partition(|((n, p), g)| {
            p.kind() == Kind::Float
                && g.kind() == Kind::Float
                && p.device() == device
                && g.device() == device
                && self.step_of(n) == step
        })
    }

    /// The update of each parameter on its own (PyTorch's single-tensor Adam).
    fn step_each(&mut self, items: Vec<((String, Tensor), Tensor)>) -> Result<()> {
        tch::no_grad(|| -> Result<()> {
            for ((name, param), grad) in &items {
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
                let _ = s.v.f_sqrt_out(&denom)?;
                let _ = denom.f_div_scalar_(bias2_sqrt)?;
                let _ = denom.f_add_scalar_(self.eps)?;
                // m / denom, into denom's storage too (elementwise: the output may alias).
                let mut update = s.m.f_div_out(&denom, &denom)?;
                let _ = update.f_mul_scalar_(self.lr / bias1)?;
                let _ = param.f_sub_(&update)?;
            }
            Ok(())
        })
    }

    /// The update of [`Adam::step`] for parameters of one step count, float32 on one device,
    /// all with a gradient (see [`Adam::partition`]), as one pass over flat buffers: the
    /// per-tensor loop spends ~13 small ops on each of hundreds of tensors (most of them norm
    /// weights and biases); here the gradients and parameters are concatenated once, the
    /// moments live in two flat buffers (each parameter's moments are views of them), and the
    /// same elementwise ops run once.
    fn flat_step(&mut self, params: &[(String, Tensor)], grads: &[Tensor]) -> Result<()> {
        let Some(first) = params.first() else {
            return Ok(());
        };
        let device = first.1.device();
        let step = self.step_of(&first.0);
        let (mut m, mut v) = self.flat_moments(params, device)?;
        tch::no_grad(|| -> Result<()> {
            let flat = |ts: Vec<Tensor>| Tensor::f_cat(&ts, 0);
            let mut g = flat(grads.iter().map(|g| g.reshape([-1])).collect())?;
            if self.weight_decay != 0.0 {
                let p = flat(params.iter().map(|(_, p)| p.reshape([-1])).collect())?;
                let _ = g.f_add_(&(&p * self.weight_decay))?;
            }
            let t = (step + 1) as f64;
            let _ = m.f_lerp_(&g, 1.0 - self.beta1)?;
            let _ = v.f_mul_scalar_(self.beta2)?;
            let _ = g.f_mul_(&g.shallow_clone())?; // g^2, in place: g is not read again
            let _ = v.f_add_(&g.f_mul_scalar_(1.0 - self.beta2)?)?;
            let bias1 = 1.0 - self.beta1.powf(t);
            let bias2_sqrt = (1.0 - self.beta2.powf(t)).sqrt();
            let mut denom = g;
            let _ = v.f_sqrt_out(&denom)?;
            let _ = denom.f_div_scalar_(bias2_sqrt)?;
            let _ = denom.f_add_scalar_(self.eps)?;
            let mut update = m.f_div_out(&denom, &denom)?;
            let _ = update.f_mul_scalar_(self.lr / bias1)?;
            let mut offset = 0;
            for (_, param) in params {
                let n = param.numel() as i64;
                let mut param = param.shallow_clone();
                let _ = param.f_sub_(&update.narrow(0, offset, n).view_as(&param))?;
                offset += n;
            }
            Ok(())
        })?;
        for (name, _) in params {
            if let Some(s) = self.state.get_mut(name) {
                s.step += 1;
            }
        }
        Ok(())
    }

    /// Flat first and second moments of `params` in their order, each parameter's moments
    /// made views of them (its old values copied in, zeros for a new parameter); reused while
    /// they already are exactly these views.
    fn flat_moments(
        &mut self,
        params: &[(String, Tensor)],
        device: tch::Device,
    ) -> Result<(Tensor, Tensor)> {
        if let Some((names, m, v)) = &self.flat {
            if names.iter().eq(params.iter().map(|(n, _)| n)) {
                return Ok((m.shallow_clone(), v.shallow_clone()));
            }
        }
        let total: i64 = params.iter().map(|(_, p)| p.numel() as i64).sum();
        let m = Tensor::f_zeros([total], (Kind::Float, device))?;
        let v = Tensor::f_zeros([total], (Kind::Float, device))?;
        let mut offset = 0;
        for (name, param) in params {
            let n = param.numel() as i64;
            let mut m_view = m.narrow(0, offset, n).view_as(param);
            let mut v_view = v.narrow(0, offset, n).view_as(param);
            if let Some(s) = self.state.get(name) {
                tch::no_grad(|| -> Result<()> {
                    m_view.f_copy_(&s.m)?;
                    v_view.f_copy_(&s.v)?;
                    Ok(())
                })?;
            }
            let step = self.step_of(name);
            self.state.insert(
                name.clone(),
                Moments {
                    step,
                    m: m_view,
                    v: v_view,
                },
            );
            offset += n;
        }
        let names = params.iter().map(|(n, _)| n.clone()).collect();
        self.flat = Some((names, m.shallow_clone(), v.shallow_clone()));
        Ok((m, v))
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
            flat: None,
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

    /// The flat update equals the per-tensor one bit for bit (the same elementwise ops on every
    /// element), also after a step where one parameter had no gradient (its own step count).
    #[test]
    fn train_adam_flat_update_equals_the_per_tensor_one() {
        let make = || {
            (0..4)
                .map(|i| {
                    let values: Vec<f32> = (0..(3 + 5 * i))
                        .map(|j| (j as f32 * 0.37 + i as f32).sin())
                        .collect();
                    (
                        format!("p{i}"),
                        Tensor::from_slice(&values).set_requires_grad(true),
                    )
                })
                .collect::<Vec<_>>()
        };
        let (flat_params, each_params) = (make(), make());
        let (mut flat, mut each) = (Adam::new(0.01, 1e-3), Adam::new(0.01, 1e-3));
        for step in 0..4 {
            let grads = |params: &[(String, Tensor)]| -> Vec<Tensor> {
                params
                    .iter()
                    .enumerate()
                    .map(|(i, (_, p))| {
                        if step == 1 && i == 2 {
                            Tensor::new() // no gradient this step
                        } else {
                            tch::no_grad(|| (p * p * (step as f64 + 1.0)).cos())
                        }
                    })
                    .collect()
            };
            let g = grads(&flat_params);
            flat.step(&flat_params, &g).unwrap();
            let g = grads(&each_params);
            let items = each_params
                .iter()
                .zip(g)
                .filter(|(_, g)| g.defined())
                .map(|((n, p), g)| ((n.clone(), p.shallow_clone()), g))
                .collect();
            each.step_each(items).unwrap();
        }
        for ((name, a), (_, b)) in flat_params.iter().zip(&each_params) {
            assert!(a.equal(b), "{name}: flat {a:?} vs per tensor {b:?}");
            assert_eq!(flat.step_of(name), each.step_of(name));
        }
        assert_eq!(flat.step_of("p2"), 3);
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
