//! `log.csv` (one row per epoch: the mean train losses, the validation loss and the
//! validation pairs' PIR, IR, FMR and RR) and `curves.png` (left: the losses; right: the
//! validation metrics) of a run folder.

use std::path::Path;

use glass_model::step::LossTerms;
use image::{Rgb, RgbImage};

use crate::error::{bad, io_err, Result};

/// Sums of the loss terms over an epoch.
#[derive(Debug, Default)]
pub struct EpochSums {
    sum: LossTerms,
    count: usize,
}

impl EpochSums {
    /// Adds one step's losses.
    pub fn push(&mut self, t: &LossTerms) {
        self.sum.add(t);
        self.count += 1;
    }

    /// The mean of the steps so far (zeros before the first).
    pub fn mean(&self) -> LossTerms {
        if self.count == 0 {
            LossTerms::default()
        } else {
            self.sum.scaled(1.0 / self.count as f64)
        }
    }
}

/// The validation pairs' registration metrics of an epoch (means over the pairs, in [0, 1]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValMetrics {
    /// Patch inlier ratio (eval.py's: both overlaps > 0).
    pub pir: f64,
    /// Inlier ratio of the fine matches (5 cm).
    pub ir: f64,
    /// Feature matching recall (IR >= 0.1).
    pub fmr: f64,
    /// Registration recall (RMSE < 0.1 m).
    pub rr: f64,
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
    /// The validation pairs' metrics, `None` when the split is empty (or in a log written
    /// before they were logged).
    pub metrics: Option<ValMetrics>,
    /// Wall-clock seconds of the epoch (training and validation).
    pub seconds: f64,
}

/// The header of `log.csv`.
pub const LOG_HEADER: &str = "epoch,step,lr,loss,coarse,fine,normal,consistency,val_loss,\
                              val_pir,val_ir,val_fmr,val_rr,seconds";

/// Fields of a row written before the validation metrics were logged.
const OLD_FIELDS: usize = 10;

impl LogRow {
    /// The CSV line (no newline). Floats are written with Rust's shortest round-trip form, so
    /// equal text means equal bits.
    pub fn to_csv(&self) -> String {
        let t = &self.train;
        let opt = |v: Option<f64>| v.map(|v| format!("{v:?}")).unwrap_or_default();
        let m = self.metrics;
        format!(
            "{},{},{:?},{:?},{:?},{:?},{:?},{:?},{},{},{},{},{},{:.3}",
            self.epoch,
            self.step,
            self.lr,
            t.total,
            t.coarse,
            t.fine,
            t.normal,
            t.consistency,
            opt(self.val),
            opt(m.map(|m| m.pir)),
            opt(m.map(|m| m.ir)),
            opt(m.map(|m| m.fmr)),
            opt(m.map(|m| m.rr)),
            self.seconds
        )
    }

    /// Parses a line of [`LogRow::to_csv`] (or of the older 10-field log without metrics).
    pub fn parse(line: &str) -> Result<LogRow> {
        let f: Vec<&str> = line.trim().split(',').collect();
        let fields = LOG_HEADER.split(',').count();
        if f.len() != fields && f.len() != OLD_FIELDS {
            return Err(bad(format!(
                "log row '{line}' has {} fields, expected {fields}",
                f.len()
            )));
        }
        let malformed = |i: usize| bad(format!("log row '{line}': field {} is malformed", i + 1));
        let num = |i: usize| -> Result<f64> { f[i].parse::<f64>().map_err(|_| malformed(i)) };
        let opt = |i: usize| -> Result<Option<f64>> {
            if f[i].is_empty() {
                Ok(None)
            } else {
                num(i).map(Some)
            }
        };
        let metrics = if f.len() == OLD_FIELDS || f[9].is_empty() {
            None
        } else {
            Some(ValMetrics {
                pir: num(9)?,
                ir: num(10)?,
                fmr: num(11)?,
                rr: num(12)?,
            })
        };
        Ok(LogRow {
            epoch: f[0].parse().map_err(|_| malformed(0))?,
            step: f[1].parse().map_err(|_| malformed(1))?,
            lr: num(2)?,
            train: LossTerms {
                total: num(3)?,
                coarse: num(4)?,
                fine: num(5)?,
                normal: num(6)?,
                consistency: num(7)?,
            },
            val: opt(8)?,
            metrics,
            seconds: num(f.len() - 1)?,
        })
    }
}

/// The CSV text of `rows` with its header.
pub fn log_text(rows: &[LogRow]) -> String {
    let mut log = String::from(LOG_HEADER);
    log.push('\n');
    for r in rows {
        log.push_str(&r.to_csv());
        log.push('\n');
    }
    log
}

/// Reads the rows of a `log.csv` (missing file: none).
pub fn read_log(path: &Path) -> Result<Vec<LogRow>> {
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| LogRow::parse(l).map_err(|e| bad(format!("{}: {e}", path.display()))))
        .collect()
}

/// One curve of a panel.
struct Series {
    colour: Rgb<u8>,
    values: Vec<f64>,
}

/// Draws `series` (one value per row) into the `width` x `height` panel at `(x0, 0)` of `img`:
/// axes, and each curve over the common range of the panel (linear: log scale would hide zeros).
fn draw_panel(img: &mut RgbImage, x0: u32, width: u32, series: &[Series]) {
    let (h, margin) = (img.height(), 30u32);
    let n = series.first().map_or(0, |s| s.values.len());
    if n < 2 {
        return;
    }
    let finite = series
        .iter()
        .flat_map(|s| s.values.iter())
        .filter(|x| x.is_finite());
    let max = finite.clone().fold(f64::MIN, |a, &b| a.max(b));
    let min = finite.fold(f64::MAX, |a, &b| a.min(b)).min(0.0);
    let span = if max > min { max - min } else { 1.0 };
    let to_xy = |i: usize, y: f64| -> (f64, f64) {
        let x = f64::from(x0 + margin) + i as f64 * f64::from(width - 2 * margin) / (n - 1) as f64;
        let y = f64::from(h - margin) - (y - min) / span * f64::from(h - 2 * margin);
        (x, y)
    };
    let grey = Rgb([128, 128, 128]);
    for x in x0 + margin..x0 + width - margin {
        img.put_pixel(x, h - margin, grey);
    }
    for y in margin..=h - margin {
        img.put_pixel(x0 + margin, y, grey);
    }
    for s in series {
        for i in 1..s.values.len() {
            let (a, b) = (s.values[i - 1], s.values[i]);
            if !(a.is_finite() && b.is_finite()) {
                continue;
            }
            let (xa, ya) = to_xy(i - 1, a);
            let (xb, yb) = to_xy(i, b);
            let steps = ((xb - xa).abs().max((yb - ya).abs()).ceil() as usize).max(1);
            for k in 0..=steps {
                let f = k as f64 / steps as f64;
                let (x, y) = (xa + f * (xb - xa), ya + f * (yb - ya));
                for (dx, dy) in [(0i64, 0i64), (1, 0), (0, 1)] {
                    let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                    if (0..i64::from(img.width())).contains(&px) && (0..i64::from(h)).contains(&py)
                    {
                        img.put_pixel(px as u32, py as u32, s.colour);
                    }
                }
            }
        }
    }
}

/// Colours of the curves: total (black), coarse, fine, normal, consistency, validation loss.
pub const LOSS_COLOURS: [Rgb<u8>; 6] = [
    Rgb([0, 0, 0]),
    Rgb([31, 119, 180]),
    Rgb([44, 160, 44]),
    Rgb([148, 103, 189]),
    Rgb([140, 86, 75]),
    Rgb([214, 39, 40]),
];
/// Colours of the validation metrics: PIR, IR, FMR, RR.
pub const METRIC_COLOURS: [Rgb<u8>; 4] = [
    Rgb([31, 119, 180]),
    Rgb([255, 127, 14]),
    Rgb([44, 160, 44]),
    Rgb([0, 0, 0]),
];

/// The curves of a run as a 1040x400 picture: left (640 wide) the train losses per term and the
/// validation loss, right (400 wide) the validation PIR, IR, FMR and RR; `None` with fewer than
/// two rows.
pub fn plot_curves(rows: &[LogRow]) -> Option<RgbImage> {
    if rows.len() < 2 {
        return None;
    }
    let mut img = RgbImage::from_pixel(1040, 400, Rgb([255, 255, 255]));
    let term = |f: fn(&LogRow) -> f64, c: usize| Series {
        colour: LOSS_COLOURS[c],
        values: rows.iter().map(f).collect(),
    };
    let losses = [
        term(|r| r.train.total, 0),
        term(|r| r.train.coarse, 1),
        term(|r| r.train.fine, 2),
        term(|r| r.train.normal, 3),
        term(|r| r.train.consistency, 4),
        term(|r| r.val.unwrap_or(f64::NAN), 5),
    ];
    draw_panel(&mut img, 0, 640, &losses);
    let metric = |f: fn(&ValMetrics) -> f64, c: usize| Series {
        colour: METRIC_COLOURS[c],
        values: rows
            .iter()
            .map(|r| r.metrics.as_ref().map_or(f64::NAN, f))
            .collect(),
    };
    let metrics = [
        metric(|m| m.pir, 0),
        metric(|m| m.ir, 1),
        metric(|m| m.fmr, 2),
        metric(|m| m.rr, 3),
    ];
    draw_panel(&mut img, 640, 400, &metrics);
    Some(img)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(epoch: usize) -> LogRow {
        LogRow {
            epoch,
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
            metrics: Some(ValMetrics {
                pir: 0.25,
                ir: 1.0 / 7.0,
                fmr: 0.5,
                rr: 0.125,
            }),
            seconds: 1.25,
        }
    }

    #[test]
    fn train_log_rows_round_trip_exactly() {
        let row = row(3);
        assert_eq!(LogRow::parse(&row.to_csv()).unwrap(), row);
        let no_val = LogRow {
            val: None,
            metrics: None,
            ..row.clone()
        };
        assert_eq!(LogRow::parse(&no_val.to_csv()).unwrap(), no_val);
        assert_eq!(LOG_HEADER.split(',').count(), 14);
        // A row of the older 10-field log reads without metrics.
        let old = "3,12,9.025e-5,0.30000000000000004,0.3333333333333333,2.5,0.0,1e-9,2.75,1.250";
        let parsed = LogRow::parse(old).unwrap();
        assert_eq!(parsed.metrics, None);
        assert_eq!(parsed.val, Some(2.75));
        assert_eq!(parsed.seconds, 1.25);
        assert!(LogRow::parse("1,2,3").is_err());
        assert!(LogRow::parse(&row.to_csv().replace("0.25", "x")).is_err());
    }

    #[test]
    fn train_curves_draw_losses_and_metrics() {
        let rows: Vec<LogRow> = (0..3)
            .map(|i| LogRow {
                train: LossTerms {
                    total: 3.0 - i as f64,
                    ..LossTerms::default()
                },
                metrics: Some(ValMetrics {
                    pir: 0.1 * i as f64,
                    ir: 0.05 * i as f64,
                    fmr: 0.2 * i as f64,
                    rr: 0.3 * i as f64,
                }),
                ..row(i + 1)
            })
            .collect();
        assert!(plot_curves(&rows[..1]).is_none());
        let img = plot_curves(&rows).unwrap();
        let left_black = (0..640)
            .flat_map(|x| (0..400).map(move |y| (x, y)))
            .filter(|&(x, y)| *img.get_pixel(x, y) == Rgb([0, 0, 0]))
            .count();
        let right_black = (640..1040)
            .flat_map(|x| (0..400).map(move |y| (x, y)))
            .filter(|&(x, y)| *img.get_pixel(x, y) == Rgb([0, 0, 0]))
            .count();
        assert!(
            left_black > 100,
            "{left_black} pixels of the total-loss curve"
        );
        assert!(right_black > 100, "{right_black} pixels of the RR curve");
    }
}
