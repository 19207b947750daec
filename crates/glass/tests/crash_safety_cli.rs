//! Crash safety: a command killed with SIGKILL at a random moment and then run again (it
//! resumes) leaves the same files, byte for byte, as an uninterrupted run, and no temporary
//! files.
//! - `glass prepare 7scenes` of a tiny synthetic room: killed at about 20 %, 50 % and 80 % of
//!   the uninterrupted run's time (seeded jitter), rerun with the same command. Every file
//!   compares equal; none of them records timings.
//! - `glass train` (`tiny`, 3 epochs of 2 pairs, `--threads 1`): killed at a seeded random
//!   moment after the first epoch's files exist, rerun with `--resume`. The checkpoint, the
//!   train state, config.toml and curves.png are equal byte for byte; log.csv is equal except
//!   for its `seconds` column (wall-clock time).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{files_under, glass, ok, tiny_benchmark};

fn as_str(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// A seeded fraction in [0, 1) (splitmix64).
fn fraction(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *seed;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Runs the glass binary until done, returning the wall time.
fn timed(args: &[&str]) -> Duration {
    let start = Instant::now();
    ok(&glass(args));
    start.elapsed()
}

/// Starts the glass binary; kills it with SIGKILL once `ready` holds and `delay` more has
/// passed (or lets it finish). Returns whether it was killed before it exited.
fn kill_after(args: &[&str], ready: &dyn Fn() -> bool, delay: Duration) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    while !ready() {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let deadline = Instant::now() + delay;
    while Instant::now() < deadline {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let killed = child.try_wait().unwrap().is_none();
    child.kill().unwrap(); // SIGKILL on unix
    child.wait().unwrap();
    killed
}

/// The same files (names and bytes) under both folders, except those `special` compares (it
/// returns true for them),
/// and no temporary files.
type Compare<'a> = &'a dyn Fn(&Path, &[u8], &[u8]) -> bool;

fn assert_same_files(a: &Path, b: &Path, special: Compare<'_>) {
    let (fa, fb) = (files_under(a), files_under(b));
    assert_eq!(fa, fb, "the files of {} and {}", a.display(), b.display());
    for rel in &fa {
        let name = rel.file_name().unwrap().to_string_lossy();
        assert!(
            !name.starts_with('.') && !name.ends_with(".tmp"),
            "temporary file {}",
            rel.display()
        );
        let (x, y) = (
            std::fs::read(a.join(rel)).unwrap(),
            std::fs::read(b.join(rel)).unwrap(),
        );
        if !special(rel, &x, &y) {
            assert!(x == y, "{} differs", rel.display());
        }
    }
}

#[test]
fn prepare_killed_and_rerun_writes_the_files_of_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    ok(&glass(&[
        "synth",
        "--out",
        raw.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "150",
        "--sequences",
        "2",
        "--seed",
        "4",
        "--clean",
    ]));
    let prepare = |out: &Path| -> Vec<String> {
        [
            "prepare",
            "7scenes",
            "--raw",
            raw.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--pixel-stride",
            "2",
        ]
        .map(String::from)
        .to_vec()
    };
    let a = dir.path().join("a");
    let args_a = prepare(&a);
    let full = timed(&as_str(&args_a));
    eprintln!("uninterrupted prepare: {full:?}");
    let mut seed = 0x5eed_u64;
    for (i, share) in [0.2, 0.5, 0.8].into_iter().enumerate() {
        let b = dir.path().join(format!("b{i}"));
        let args_b = prepare(&b);
        let at = full.mul_f64(share + 0.1 * (fraction(&mut seed) - 0.5));
        let killed = kill_after(&as_str(&args_b), &|| true, at);
        let left = files_under(&b).len();
        eprintln!("prepare killed at {at:?}: {killed}, {left} files left");
        ok(&glass(&as_str(&args_b)));
        assert_same_files(&a, &b, &|_, _, _| false);
    }
}

#[test]
fn train_killed_and_resumed_writes_the_files_of_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_benchmark(dir.path(), 100, 2, 11);
    let train = |out: &Path, resume: bool| -> Vec<String> {
        let mut v: Vec<String> = [
            "train",
            "--config",
            "tiny",
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--epochs",
            "3",
            "--max-pairs",
            "2",
            "--seed",
            "3",
            "--threads",
            "1",
        ]
        .map(String::from)
        .to_vec();
        if resume {
            v.push("--resume".into());
        }
        v
    };
    let a = dir.path().join("a");
    let full = timed(&as_str(&train(&a, false)));
    eprintln!("uninterrupted train: {full:?}");

    // Two tries: at once when the first epoch's state appears (inside its commit, the
    // checkpoint still pending), and at a seeded random moment later.
    let mut seed = 0x7ea1_u64;
    let tries = [
        Duration::ZERO,
        full.mul_f64(0.1 + 0.6 * fraction(&mut seed)),
    ];
    for (i, delay) in tries.into_iter().enumerate() {
        let b = dir.path().join(format!("b{i}"));
        let state = b.join("train_state.safetensors");
        let start = Instant::now();
        let killed = kill_after(&as_str(&train(&b, false)), &|| state.is_file(), delay);
        eprintln!(
            "train killed {delay:?} after the first epoch's state ({:?} in): {killed}; files {:?}",
            start.elapsed(),
            files_under(&b)
        );
        let resumed = ok(&glass(&as_str(&train(&b, true))));
        eprintln!("{resumed}");
        compare_runs(&a, &b);
    }
}

/// The files of two training runs: log.csv equal but for the wall-clock seconds (its last
/// column), every other file byte for byte.
fn compare_runs(a: &Path, b: &Path) {
    // log.csv: equal but for the wall-clock seconds (the last column).
    let without_seconds = |bytes: &[u8]| -> Vec<String> {
        String::from_utf8_lossy(bytes)
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_same_files(a, b, &|rel, x, y| {
        if rel == Path::new("log.csv") {
            assert_eq!(without_seconds(x), without_seconds(y), "log.csv");
            return true;
        }
        false
    });
}
