//! Helpers shared by the binary's integration tests (each test file uses a part of them).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the built `glass` binary with `args`.
pub fn glass(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(args)
        .output()
        .expect("the glass binary runs")
}

/// Standard error as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Standard output, after asserting that the command succeeded.
pub fn ok(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{stdout}\n{}", stderr(out));
    stdout
}

/// A clean synthetic room (`glass synth --scenes 1 --clean`) of `frames` frames in `sequences`
/// walks, prepared with `glass prepare 7scenes --pixel-stride 4` into `dir/prepared`; returns
/// that folder (the raw render is in `dir/raw`).
pub fn tiny_benchmark(dir: &Path, frames: u32, sequences: u32, seed: u64) -> PathBuf {
    let raw = dir.join("raw");
    let prepared = dir.join("prepared");
    let (raw_s, out_s) = (raw.to_str().unwrap(), prepared.to_str().unwrap());
    let (frames, sequences, seed) = (frames.to_string(), sequences.to_string(), seed.to_string());
    ok(&glass(&[
        "synth",
        "--out",
        raw_s,
        "--scenes",
        "1",
        "--frames",
        &frames,
        "--sequences",
        &sequences,
        "--seed",
        &seed,
        "--clean",
    ]));
    ok(&glass(&[
        "prepare",
        "7scenes",
        "--raw",
        raw_s,
        "--out",
        out_s,
        "--pixel-stride",
        "4",
    ]));
    prepared
}
