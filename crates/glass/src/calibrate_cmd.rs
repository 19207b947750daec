//! `glass calibrate`: fits the success probability of a registration (P(RMSE < 0.1 m), see
//! `glass_train::reliability`) on pairs that `glass eval --pairs-csv` scored with the same
//! weights, checks it on held-out pairs of the same files, and writes the weights with the
//! calibration in their metadata. The pairs are split by a seeded hash of their image and
//! fragment names, so the fit never sees the pairs it is checked on; one CSV per group of pairs
//! (seen places, unseen scenes, ...) gives one check table per group.

use std::path::{Path, PathBuf};

use anyhow::Result;
use glass_data::io::write_atomic;
use glass_train::reliability::{
    fit, read_calibration, write_calibrated, Calibration, Outcome, ReliabilityTable, Signals,
};

use crate::eval_cmd::{check_probability, SIGNAL_COLUMNS};
use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The checkpoint the pairs were evaluated with.
    #[arg(long)]
    pub weights: PathBuf,
    /// `glass eval --pairs-csv` files of these weights, one per group of pairs (its file stem
    /// names the group in the tables), e.g. seen-walks.csv new-rooms.csv.
    #[arg(long = "pairs-csv", required = true, num_args = 1..)]
    pub pairs_csv: Vec<PathBuf>,
    /// The checkpoint to write (atomically): the weights with the calibration.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace --out when it exists (it may be --weights itself).
    #[arg(long)]
    pub force: bool,
    /// Share of the pairs held out of the fit to check it on, in [0, 0.9].
    #[arg(long, default_value_t = 0.5)]
    pub holdout: f64,
    /// Seed of the fit / check split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The default threshold of `reliable` is the lowest probability at which at least this
    /// share of the fitting pairs called reliable registered.
    #[arg(long, default_value_t = 0.98)]
    pub precision: f64,
    /// Write the fit and check tables as JSON here (atomically).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One `--pairs-csv` file's pairs, split.
struct Group {
    name: String,
    fit: Vec<Outcome>,
    check: Vec<Outcome>,
}

/// FNV-1a of the text and the seed: a split that is the same on every machine.
fn split_hash(text: &str, seed: u64) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64 ^ seed.wrapping_mul(0x0000_0100_0000_01b3);
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The pairs of a `--pairs-csv` file as outcomes, with each pair's split key.
fn read_pairs(path: &Path) -> Result<Vec<(String, Outcome)>> {
    let bad = |what: String| BadInput(format!("--pairs-csv {}: {what}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| bad("empty".into()))?
        .split(',')
        .collect();
    let column = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            bad(format!(
                "no column {name}: not a `glass eval --pairs-csv` file of this version"
            ))
        })
    };
    let (image, cloud, registered) = (
        column("image_file")?,
        column("cloud_file")?,
        column("registered")?,
    );
    let signals: Vec<usize> = SIGNAL_COLUMNS
        .split(',')
        .map(column)
        .collect::<Result<_, _>>()?;
    let mut pairs = Vec::new();
    for (i, line) in lines.enumerate() {
        let row: Vec<&str> = line.split(',').collect();
        let line_no = i + 2;
        if row.len() != header.len() {
            return Err(bad(format!(
                "line {line_no} has {} cells, the header {}",
                row.len(),
                header.len()
            ))
            .into());
        }
        let number = |j: usize| -> Result<f64, BadInput> {
            row[j].parse::<f64>().map_err(|_| {
                bad(format!(
                    "line {line_no}: {} = {:?} is not a number",
                    header[j], row[j]
                ))
            })
        };
        let success = match row[registered] {
            "1" => true,
            "0" => false,
            other => return Err(bad(format!("line {line_no}: registered = {other:?}")).into()),
        };
        let signals = if row[signals[0]].is_empty() {
            None
        } else {
            let v: Vec<f64> = signals
                .iter()
                .map(|&j| number(j))
                .collect::<Result<_, _>>()?;
            Some(Signals {
                correspondences: 0,
                inliers: v[0] as usize,
                inlier_ratio: v[1],
                mean_inlier_score: v[2],
                rms_reprojection_px: v[3],
                pose_spread_m: v[4],
                inlier_pixel_spread: v[5],
                bootstrap_spread_m: v[6],
                tight_inlier_ratio: v[7],
            })
        };
        let key = format!("{} {}", row[image], row[cloud]);
        pairs.push((key, Outcome { signals, success }));
    }
    if pairs.is_empty() {
        return Err(bad("no pairs".into()).into());
    }
    Ok(pairs)
}

fn read_groups(args: &CalibrateArgs) -> Result<Vec<Group>> {
    let cut = (args.holdout * u64::MAX as f64) as u64;
    args.pairs_csv
        .iter()
        .map(|path| {
            crate::require_file("--pairs-csv", path)?;
            let name = path
                .file_stem()
                .map_or("pairs".to_string(), |s| s.to_string_lossy().into_owned());
            let (check, fit): (Vec<_>, Vec<_>) = read_pairs(path)?
                .into_iter()
                .partition(|(key, _)| split_hash(key, args.seed) < cut);
            let outcomes = |v: Vec<(String, Outcome)>| v.into_iter().map(|(_, o)| o).collect();
            Ok(Group {
                name,
                fit: outcomes(fit),
                check: outcomes(check),
            })
        })
        .collect()
}

/// The tables of every group (fit and check halves) as markdown and JSON.
fn report(calibration: &Calibration, groups: &[Group]) -> (String, serde_json::Value) {
    let mut text = String::new();
    let mut json = serde_json::Map::new();
    for g in groups {
        let fit = ReliabilityTable::of(calibration, &g.fit, calibration.threshold);
        let check = ReliabilityTable::of(calibration, &g.check, calibration.threshold);
        text.push_str(&format!(
            "\n### {}: held-out pairs (not fitted on)\n\n{}\nFitted on {} pairs of it: ECE {:.3}, \
             precision {:.1} %, failures flagged {:.1} %.\n",
            g.name,
            check.to_markdown(),
            fit.pairs,
            fit.expected_calibration_error,
            100.0 * fit.precision(),
            100.0 * fit.failures_flagged()
        ));
        json.insert(
            g.name.clone(),
            serde_json::json!({ "fit": fit, "check": check,
                "check_precision": check.precision(), "check_recall": check.recall(),
                "check_failures_flagged": check.failures_flagged() }),
        );
    }
    (text, serde_json::Value::Object(json))
}

pub fn run(args: &CalibrateArgs) -> Result<()> {
    crate::require_file("--weights", &args.weights)?;
    if !(0.0..=0.9).contains(&args.holdout) {
        return Err(BadInput(format!("--holdout {}: must be in [0, 0.9]", args.holdout)).into());
    }
    check_probability("--precision", args.precision)?;
    if args.out.exists() && !args.force {
        return Err(BadInput(format!(
            "--out {}: exists (give --force to replace it)",
            args.out.display()
        ))
        .into());
    }
    // A readable checkpoint (and a malformed old calibration reported) before the work.
    read_calibration(&args.weights).map_err(|e| BadInput(e.to_string()))?;
    let groups = read_groups(args)?;
    let fitting: Vec<(String, Vec<Outcome>)> = groups
        .iter()
        .map(|g| (g.name.clone(), g.fit.clone()))
        .collect();
    let calibration = fit(&fitting, args.precision).map_err(|e| BadInput(e.to_string()))?;
    let (text, json) = report(&calibration, &groups);
    println!(
        "Fitted P(RMSE < 0.1 m) on {} pairs with a pose ({} held out to check on); reliable at \
         p >= {:.2} (the lowest threshold with {:.0} % precision on the fitting pairs).",
        calibration.fitted_on.iter().map(|g| g.pairs).sum::<usize>(),
        groups.iter().map(|g| g.check.len()).sum::<usize>(),
        calibration.threshold,
        100.0 * args.precision
    );
    println!(
        "coefficients (standardised features): bias {:.3}",
        calibration.bias
    );
    for ((name, w), (m, s)) in calibration
        .features
        .iter()
        .zip(&calibration.weights)
        .zip(calibration.mean.iter().zip(&calibration.std))
    {
        println!("  {name:<28} {w:>8.3}   (mean {m:.4}, std {s:.4})");
    }
    println!("{text}");
    write_calibrated(&args.weights, &calibration, &args.out)?;
    if let Some(path) = &args.json {
        let all = serde_json::json!({ "calibration": calibration, "groups": json });
        write_atomic(path, serde_json::to_string_pretty(&all)?.as_bytes())?;
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
