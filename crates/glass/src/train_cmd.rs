//! `glass train --config C --data DIR --out RUN_DIR`: trains the network on the train split of a
//! prepared 2D3D-MATR benchmark (batch 1, Adam, StepLR per epoch, reference-2d3dmatr.md §4) and
//! writes into RUN_DIR after every epoch, each file atomically:
//!
//! - `last.safetensors`: the weights with the config embedded (`glass_model::checkpoint`);
//! - `train_state.safetensors`: the Adam moments and steps, the finished epochs, the seed;
//! - `log.csv`: one row per epoch (step, lr, mean train losses per term, val loss, seconds);
//! - `loss.png`: the loss curves; `config.toml`: the config;
//! - with `--keep-epochs`, `epoch-NNN.safetensors`: a copy of that epoch's `last.safetensors`,
//!   so that runs can be compared at the same epoch (the ablation tables); a fresh run also
//!   keeps its initial weights as `epoch-000.safetensors`.
//!
//! `--resume` continues from RUN_DIR and gives the same losses as an uninterrupted run: the
//! pair order depends on (seed, epoch) only, every sample's random choices on (seed, epoch,
//! pair index), and libtorch's CPU kernels are deterministic for a fixed thread count
//! (`--threads`).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use glass_data::gt::normal_labels::NormalLabelMethod;
use glass_data::matr::{MatrBenchmark, MatrPair};
use glass_model::checkpoint::{self, read_tensor_file};
use glass_model::{Matr, MatrConfig};
use indicatif::{ProgressBar, ProgressStyle};
use tch::Device;

use crate::train::adam::Adam;
use crate::train::sample::SampleOptions;
use crate::train::{
    epoch_lr, epoch_order, plot_losses, read_log, train_sample_seed, train_step, trainable,
    validate, Context as PassContext, EpochSums, LogRow, LOG_HEADER,
};
use crate::BadInput;

/// How the pseudo-normal labels are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Labels {
    /// Normals of the back-projected surface (true normals of planes), towards the camera.
    Exact,
    /// The paper's finite differences normalize(-dD/du, -dD/dv, 1).
    Paper,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// A preset (tiny, tiny-glass, paper-7scenes-glass, <base>-m1 .. -m8, ...) or a TOML config.
    /// Its neighbour limits must be set (calibrated). With --resume it may be left out (RUN_DIR's
    /// config.toml is used); given, it must equal that one.
    #[arg(long, value_name = "C")]
    pub config: Option<String>,
    /// The prepared benchmark folder (metadata/ and data/, from `glass prepare`).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// The run folder (created).
    #[arg(long, value_name = "RUN_DIR")]
    pub out: Option<PathBuf>,
    /// Total number of epochs (with --resume: train until this many are done).
    #[arg(long, default_value_t = 40)]
    pub epochs: usize,
    /// Learning rate of the first epoch.
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// L2 weight decay (added to the gradient, as torch.optim.Adam).
    #[arg(long, default_value_t = 1e-6)]
    pub weight_decay: f64,
    /// Learning-rate factor per epoch (StepLR, step 1 epoch).
    #[arg(long, default_value_t = 0.95)]
    pub lr_decay: f64,
    /// Seed of the weights, the pair order and every sample's random choices (default 7351,
    /// the reference's; with --resume: RUN_DIR's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// libtorch CPU threads (set explicitly: libtorch's CPU kernels are deterministic for a fixed
    /// thread count, so a run is bit-reproducible and resumes exactly with the same count; another
    /// count gives slightly different losses).
    #[arg(long, default_value_t = 2)]
    pub threads: i32,
    /// Continue the run in RUN_DIR from its last finished epoch (weights, Adam moments, step,
    /// seed). The other options come from this command line: give the same ones (--lr,
    /// --lr-decay, --weight-decay, --max-pairs, label and depth options, --threads) for the
    /// losses of an uninterrupted run.
    #[arg(long)]
    pub resume: bool,
    /// Use only the first N pairs of each epoch's order (and of the val split), for quick runs.
    #[arg(long)]
    pub max_pairs: Option<usize>,
    /// Validate on at most N pairs of the val split, evenly spaced over it (so every scene is
    /// seen), which bounds the time each epoch's validation takes.
    #[arg(long)]
    pub max_val_pairs: Option<usize>,
    /// Gaussian noise (standard deviation, m) added to the depth of the normal labels only.
    #[arg(long, default_value_t = 0.0)]
    pub depth_noise: f32,
    /// Fraction of pixels masked out of the depth of the normal labels only, in [0, 1].
    #[arg(long, default_value_t = 0.0)]
    pub depth_mask: f32,
    /// How the normal labels are computed from depth.
    #[arg(long, value_enum, default_value_t = Labels::Exact)]
    pub labels: Labels,
    /// External label depth: a `glass pseudo-depth` folder laid out like the benchmark's data/
    /// (default: the sensor depth).
    #[arg(long)]
    pub label_depth: Option<PathBuf>,
    /// No augmentation of the training clouds.
    #[arg(long)]
    pub no_augment: bool,
    /// Also keep each epoch's weights as RUN_DIR/epoch-NNN.safetensors (a copy of that epoch's
    /// last.safetensors; epoch-000 holds the initial weights of a fresh run), to compare runs at
    /// the same epoch.
    #[arg(long)]
    pub keep_epochs: bool,
    /// Start afresh in a non-empty RUN_DIR (its run files are replaced).
    #[arg(long)]
    pub force: bool,
}

/// The files of a run folder.
const LAST: &str = "last.safetensors";
const STATE: &str = "train_state.safetensors";
const LOG: &str = "log.csv";
const CONFIG: &str = "config.toml";
const PLOT: &str = "loss.png";
/// Format tag of the train state (on top of the optimiser's).
const STATE_FORMAT: &str = "glass-train/1";
const DEFAULT_SEED: u64 = 7351;

/// The name of the weights kept after `epoch` (1-based) with `--keep-epochs`.
fn epoch_checkpoint(epoch: usize) -> String {
    format!("epoch-{epoch:03}.safetensors")
}

/// Whether `name` is a weights file of `--keep-epochs` ([`epoch_checkpoint`]).
fn is_epoch_checkpoint(name: &str) -> bool {
    name.strip_prefix("epoch-")
        .and_then(|rest| rest.strip_suffix(".safetensors"))
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

fn bad(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(message.into()))
}

/// Name of the checkpoint of a finished epoch before the state that commits it is in place.
fn pending_last() -> String {
    format!(".{LAST}.new")
}

/// FNV-1a (64 bit) of a file's bytes, as hex: the state names the checkpoint it belongs to.
fn digest(bytes: &[u8]) -> String {
    let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{h:016x}")
}

/// Writes a safetensors file through `write` (checkpoint writes are atomic, with a canonical
/// header) as `dir/name`; returns the digest of its bytes.
fn write_safetensors(
    dir: &Path,
    name: &str,
    write: impl FnOnce(&Path) -> Result<()>,
) -> Result<String> {
    let path = dir.join(name);
    write(&path)?;
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(digest(&bytes))
}

/// Finishes the commit of an epoch that a crash interrupted: the state names the digest of
/// its checkpoint; when `last.safetensors` is not it, the pending checkpoint written before
/// the state is (it is renamed into place). Scratch files of the crash are removed.
fn finish_commit(out: &Path, meta: &std::collections::HashMap<String, String>) -> Result<()> {
    if let Some(want) = meta.get("last.digest") {
        let last = out.join(LAST);
        let have = std::fs::read(&last).map(|b| digest(&b)).unwrap_or_default();
        if &have != want {
            let pending = out.join(pending_last());
            let pending_digest = std::fs::read(&pending).map(|b| digest(&b)).ok();
            if pending_digest.as_ref() != Some(want) {
                return Err(bad(format!(
                    "{}: not the checkpoint that {} was saved with (the files are from \
                     different runs); start afresh with --force",
                    last.display(),
                    out.join(STATE).display()
                )));
            }
            std::fs::rename(&pending, &last)
                .with_context(|| format!("renaming {} into place", pending.display()))?;
        }
    }
    remove_scratch(out)
}

/// A file that an interrupted save leaves: see [`remove_scratch`].
fn is_scratch(name: &str) -> bool {
    name.starts_with(".tmp")
        || (name.starts_with('.') && name.ends_with(".tmp"))
        || name == pending_last()
}

/// Removes what an interrupted save leaves: `.NAME.tmp` scratch files, the temporary files of
/// atomic writes (`.tmp*`), and a pending checkpoint that no state names.
fn remove_scratch(out: &Path) -> Result<()> {
    remove_files_named(out, is_scratch)
}

/// Removes the files of `out` whose name satisfies `pick`.
fn remove_files_named(out: &Path, pick: impl Fn(&str) -> bool) -> Result<()> {
    let entries = std::fs::read_dir(out).with_context(|| format!("reading {}", out.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("reading {}", out.display()))?;
        if pick(&entry.file_name().to_string_lossy()) && entry.path().is_file() {
            std::fs::remove_file(entry.path())
                .with_context(|| format!("removing {}", entry.path().display()))?;
        }
    }
    Ok(())
}

/// log.csv and loss.png of `rows`.
fn write_log(out: &Path, rows: &[LogRow]) -> Result<()> {
    let mut log = String::from(LOG_HEADER);
    log.push('\n');
    for r in rows {
        log.push_str(&r.to_csv());
        log.push('\n');
    }
    glass_data::io::write_atomic(out.join(LOG), log.as_bytes())?;
    if let Some(img) = plot_losses(rows) {
        glass_data::io::write_png_rgb(out.join(PLOT), &img)?;
    }
    Ok(())
}

/// The run state read back for --resume.
struct Resumed {
    /// The log row of the last finished epoch (seconds 0), kept in the state in case the
    /// crash came before log.csv was written.
    last_row: Option<LogRow>,
    epochs_done: usize,
    step: u64,
    seed: u64,
    adam: Adam,
}

fn read_state(out: &Path, device: Device) -> Result<Resumed> {
    let path = out.join(STATE);
    let (adam, meta) = Adam::load(&path, device)?;
    let get = |key: &str| -> Result<u64> {
        meta.get(key)
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("{}: no valid {key}", path.display()))
    };
    if meta.get("glass.train").map(String::as_str) != Some(STATE_FORMAT) {
        bail!(
            "{}: not a glass train state ({STATE_FORMAT})",
            path.display()
        );
    }
    finish_commit(out, &meta)?;
    let last_row = match meta.get("log.row") {
        Some(line) => Some(LogRow::parse(line).with_context(|| format!("{}", path.display()))?),
        None => None,
    };
    Ok(Resumed {
        last_row,
        epochs_done: get("epoch")? as usize,
        step: get("step")?,
        seed: get("seed")?,
        adam,
    })
}

/// The files of a finished run folder that a fresh run (--force) replaces, the epochs kept by
/// `--keep-epochs` included (they would mix with the new run's).
fn clear_run_files(out: &Path) -> Result<()> {
    for name in [LAST, STATE, LOG, CONFIG, PLOT] {
        let p = out.join(name);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    remove_files_named(out, |name| is_scratch(name) || is_epoch_checkpoint(name))
}

fn progress_bar(len: u64, epoch: usize, epochs: usize) -> ProgressBar {
    let bar = ProgressBar::new(len).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} pairs, {per_sec} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("epoch {epoch}/{epochs}"));
    bar
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let data = args
        .data
        .as_ref()
        .ok_or_else(|| bad("--data DIR is required: the prepared benchmark folder"))?;
    let out = args
        .out
        .as_ref()
        .ok_or_else(|| bad("--out RUN_DIR is required: the run folder"))?;
    if args.threads < 1 {
        return Err(bad(format!("--threads {}: must be >= 1", args.threads)));
    }
    let positive = |x: f64| x > 0.0 && x.is_finite();
    if !(positive(args.lr) && positive(args.lr_decay)) {
        return Err(bad("--lr and --lr-decay must be finite and > 0"));
    }
    if !(args.weight_decay >= 0.0 && args.weight_decay.is_finite()) {
        return Err(bad("--weight-decay must be finite and >= 0"));
    }
    if !(args.depth_noise >= 0.0 && args.depth_noise.is_finite()) {
        return Err(bad(format!(
            "--depth-noise {}: must be finite and >= 0",
            args.depth_noise
        )));
    }
    if !(0.0..=1.0).contains(&args.depth_mask) {
        return Err(bad(format!(
            "--depth-mask {}: must be in [0, 1]",
            args.depth_mask
        )));
    }
    if args.max_pairs == Some(0) {
        return Err(bad("--max-pairs 0: must be >= 1"));
    }
    if args.max_val_pairs == Some(0) {
        return Err(bad("--max-val-pairs 0: must be >= 1"));
    }
    if let Some(dir) = &args.label_depth {
        if !dir.is_dir() {
            return Err(bad(format!(
                "--label-depth {}: not a folder",
                dir.display()
            )));
        }
    }
    tch::set_num_threads(args.threads);
    let device = crate::parse_device(&args.device)?;

    // The run folder.
    // Scratch files of a run killed before its first epoch was saved do not count.
    let in_use = out.is_dir()
        && std::fs::read_dir(out)
            .with_context(|| format!("reading {}", out.display()))?
            .any(|e| e.is_ok_and(|e| !is_scratch(&e.file_name().to_string_lossy())));
    if out.exists() && !out.is_dir() {
        return Err(bad(format!("--out {}: not a folder", out.display())));
    }
    if args.resume && args.force {
        return Err(bad("--resume and --force exclude each other"));
    }
    if in_use && !args.resume && !args.force {
        return Err(bad(format!(
            "{} is not empty: pass --resume to continue its run or --force to start afresh",
            out.display()
        )));
    }
    if args.resume
        && !(out.join(STATE).is_file()
            && (out.join(LAST).is_file() || out.join(pending_last()).is_file()))
    {
        return Err(bad(format!(
            "--resume: {} holds no finished epoch ({STATE} and {LAST}); start without --resume",
            out.display()
        )));
    }
    let stored_config = out.join(CONFIG);
    let config = match (&args.config, args.resume) {
        (Some(name), _) => MatrConfig::from_name_or_file(name).map_err(|e| bad(e.to_string()))?,
        (None, true) if stored_config.is_file() => {
            MatrConfig::from_toml_file(&stored_config).map_err(|e| bad(e.to_string()))?
        }
        (None, _) => return Err(bad("--config is required (a preset or a TOML file)")),
    };
    if config.model.point_backbone.neighbour_limits.is_none() {
        return Err(bad(format!(
            "config {}: model.point_backbone.neighbour_limits is not set: calibrate them on the \
             training set (glass_geometry::pyramid::NeighbourCalibration) and write them into a \
             TOML config, or use a tiny* preset",
            args.config.as_deref().unwrap_or(CONFIG)
        )));
    }
    let bench = MatrBenchmark::open(data)?;
    let train_pairs = bench.read_split("train")?;
    if train_pairs.is_empty() {
        return Err(bad(format!(
            "{}: the train split has no pairs",
            data.display()
        )));
    }
    let mut val_pairs: Vec<MatrPair> = match bench.metadata_path("val") {
        Ok(_) => bench.read_split("val")?,
        Err(_) => Vec::new(),
    };
    if let Some(max) = args.max_pairs {
        val_pairs.truncate(max);
    }
    if let Some(max) = args.max_val_pairs {
        val_pairs = evenly_spaced(val_pairs, max);
    }

    let mut model;
    let mut last_row = None;
    let (mut adam, epochs_done, mut step, seed) = if args.resume {
        let r = read_state(out, device)?;
        if let Some(seed) = args.seed {
            if seed != r.seed {
                return Err(bad(format!(
                    "--seed {seed}: the run in {} was started with seed {}",
                    out.display(),
                    r.seed
                )));
            }
        }
        if stored_config.is_file() {
            let stored = std::fs::read_to_string(&stored_config)?;
            if stored != config.to_toml_string() {
                return Err(bad(format!(
                    "--config differs from the run's {} (leave --config out to use it)",
                    stored_config.display()
                )));
            }
        }
        let last = out.join(LAST);
        let file = read_tensor_file(&last)?;
        let embedded = checkpoint::embedded_config(&file, &last)?;
        if embedded.to_toml_string() != config.to_toml_string() {
            return Err(bad(format!("{}: made with another config", last.display())));
        }
        model = Matr::new(&config, device, r.seed)?;
        checkpoint::load_weights(&mut model, &file.tensors, &last)?;
        r.adam.check_against(&trainable(&model))?;
        let mut adam = r.adam;
        adam.weight_decay = args.weight_decay;
        last_row = r.last_row;
        (adam, r.epochs_done, r.step, r.seed)
    } else {
        if in_use {
            clear_run_files(out)?;
        } else if out.is_dir() {
            remove_scratch(out)?;
        }
        let seed = args.seed.unwrap_or(DEFAULT_SEED);
        model = Matr::new(&config, device, seed)?;
        if args.keep_epochs {
            // Epoch 0 of a learning curve: the initial weights.
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            checkpoint::save(&model, &out.join(epoch_checkpoint(0)))?;
        }
        (Adam::new(args.lr, args.weight_decay), 0, 0, seed)
    };
    // Rows of epochs that a crash left behind the state are dropped; the state's own row is
    // restored when the crash came before log.csv was written.
    let mut rows: Vec<LogRow> = read_log(&out.join(LOG))?
        .into_iter()
        .filter(|r| r.epoch <= epochs_done)
        .collect();
    if let Some(row) = last_row {
        if !rows.iter().any(|r| r.epoch == row.epoch) {
            rows.push(row);
            write_log(out, &rows)?;
        }
    }
    if epochs_done >= args.epochs {
        println!(
            "{}: {epochs_done} epochs already done (--epochs {})",
            out.display(),
            args.epochs
        );
        return Ok(());
    }

    let sample_opts = SampleOptions {
        augment: !args.no_augment,
        label_method: match args.labels {
            Labels::Exact => NormalLabelMethod::Exact,
            Labels::Paper => NormalLabelMethod::Paper,
        },
        label_depth: args.label_depth.clone(),
        depth_noise_sigma_m: args.depth_noise,
        depth_mask_ratio: args.depth_mask,
        ..SampleOptions::default()
    };
    let cx = PassContext {
        bench: &bench,
        config: &config,
        sample: &sample_opts,
        device,
    };
    let params = trainable(&model);
    println!(
        "training {} ({} trainable tensors) on {} train / {} val pairs of {}, epochs {}..{}, seed \
         {seed}, {} threads, device {:?}",
        args.config.as_deref().unwrap_or(CONFIG),
        params.len(),
        train_pairs.len(),
        val_pairs.len(),
        data.display(),
        epochs_done + 1,
        args.epochs,
        args.threads,
        device
    );

    for epoch in epochs_done..args.epochs {
        let start = Instant::now();
        adam.lr = epoch_lr(args.lr, args.lr_decay, epoch);
        let mut order = epoch_order(train_pairs.len(), seed, epoch);
        if let Some(max) = args.max_pairs {
            order.truncate(max);
        }
        let bar = progress_bar(order.len() as u64, epoch + 1, args.epochs);
        let mut sums = EpochSums::default();
        let mut sample_secs = 0.0;
        for (k, &index) in order.iter().enumerate() {
            let epoch_f = epoch as f64 + k as f64 / order.len() as f64;
            let (terms, secs) = train_step(
                &model,
                &params,
                &mut adam,
                &cx,
                &train_pairs[index],
                train_sample_seed(seed, epoch, index),
                epoch,
                epoch_f,
            )
            .inspect_err(|_| bar.abandon())?;
            step += 1;
            sample_secs += secs;
            sums.push(&terms);
            bar.set_message(format!(
                "loss {:.4} (coarse {:.4} fine {:.4} normal {:.4} consistency {:.4})",
                terms.total, terms.coarse, terms.fine, terms.normal, terms.consistency
            ));
            bar.inc(1);
        }
        bar.finish_and_clear();
        let train_secs = start.elapsed().as_secs_f64();
        let val = validate(&model, &cx, &val_pairs, seed, epoch)?;
        let row = LogRow {
            epoch: epoch + 1,
            step,
            lr: adam.lr,
            train: sums.mean(),
            val: val.map(|v| v.total),
            seconds: start.elapsed().as_secs_f64(),
        };

        // The run files, each atomically, committed by the state: the checkpoint is written
        // under a pending name first, then the state (naming the checkpoint's digest and
        // holding the log row), then the checkpoint is renamed into place and the log written.
        // A crash at any point leaves a state whose checkpoint is in place or pending
        // ([`finish_commit`] on --resume).
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        glass_data::io::write_atomic(out.join(CONFIG), config.to_toml_string().as_bytes())?;
        let last_digest =
            write_safetensors(out, &pending_last(), |p| Ok(checkpoint::save(&model, p)?))?;
        let meta = BTreeMap::from([
            ("glass.train".to_string(), STATE_FORMAT.to_string()),
            ("epoch".to_string(), (epoch + 1).to_string()),
            ("step".to_string(), step.to_string()),
            ("seed".to_string(), seed.to_string()),
            ("last.digest".to_string(), last_digest),
            (
                "log.row".to_string(),
                LogRow {
                    seconds: 0.0,
                    ..row.clone()
                }
                .to_csv(),
            ),
        ]);
        write_safetensors(out, STATE, |p| adam.save(p, &meta))?;
        std::fs::rename(out.join(pending_last()), out.join(LAST))
            .with_context(|| format!("renaming {} into place", pending_last()))?;
        rows.push(row.clone());
        write_log(out, &rows)?;
        if args.keep_epochs {
            checkpoint::save(&model, &out.join(epoch_checkpoint(epoch + 1)))?;
        }
        let t = &row.train;
        println!(
            "epoch {}/{}: loss {:.5} (coarse {:.5}, fine {:.5}, normal {:.5}, consistency \
             {:.5}), val {}, lr {:.3e}, {:.3} s/step ({:.3} s of it building the sample), \
             {:.1} s",
            epoch + 1,
            args.epochs,
            t.total,
            t.coarse,
            t.fine,
            t.normal,
            t.consistency,
            row.val.map_or("-".to_string(), |v| format!("{v:.5}")),
            row.lr,
            train_secs / order.len() as f64,
            sample_secs / order.len() as f64,
            row.seconds
        );
        std::io::stdout().flush().ok();
    }
    println!("wrote {}", out.display());
    Ok(())
}

/// At most `max` of `items`, evenly spaced over them (the first included), in their order.
fn evenly_spaced<T>(items: Vec<T>, max: usize) -> Vec<T> {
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
    use super::{clear_run_files, epoch_checkpoint, evenly_spaced, is_epoch_checkpoint};

    #[test]
    fn a_fresh_run_removes_the_old_runs_files_and_kept_epochs_only() {
        let dir = tempfile::tempdir().unwrap();
        let run_files = [
            "last.safetensors",
            "log.csv",
            "epoch-001.safetensors",
            "epoch-002.safetensors",
        ];
        let other = ["notes.txt", "epoch-best.safetensors"];
        for name in run_files.iter().chain(&other) {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        clear_run_files(dir.path()).unwrap();
        for name in run_files {
            assert!(!dir.path().join(name).exists(), "{name}");
        }
        for name in other {
            assert!(dir.path().join(name).exists(), "{name}");
        }
    }

    #[test]
    fn epoch_checkpoints_are_named_by_their_epoch_and_recognised() {
        assert_eq!(epoch_checkpoint(7), "epoch-007.safetensors");
        assert_eq!(epoch_checkpoint(1234), "epoch-1234.safetensors");
        assert!(is_epoch_checkpoint(&epoch_checkpoint(12)));
        for other in [
            "last.safetensors",
            "epoch-.safetensors",
            "epoch-1a.safetensors",
            "epoch-001.safetensors.tmp",
        ] {
            assert!(!is_epoch_checkpoint(other), "{other}");
        }
    }

    #[test]
    fn evenly_spaced_keeps_all_or_spreads_the_choice() {
        assert_eq!(evenly_spaced(vec![1, 2, 3], 5), vec![1, 2, 3]);
        assert_eq!(evenly_spaced((0..10).collect(), 3), vec![0, 3, 6]);
        assert_eq!(evenly_spaced((0..10).collect(), 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(evenly_spaced((0..7).collect(), 1), vec![0]);
    }
}
